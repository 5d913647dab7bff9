//! DeepMimic `humanoid3d_*.txt` clips (the format pybullet ships), mapped onto SMPL-22.
