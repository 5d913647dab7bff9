//! BVH motion capture files: read any hierarchy onto SMPL-22, write SMPL-22 motion.
