<!-- G1-class body tree below the pelvis. Included inside the pelvis body by g1.xml and
     g1_fixed.xml. Left leg, waist yaw and left arm up to the wrist roll: the published
     kinematics of the reference (quats w x y z); right side mirrored (y negated, x/z rotations
     and x/z-axis ranges negated). Waist roll/pitch offsets, wrist pitch/yaw, hands, head and all
     shapes are the project's own plausible values (robots/README.md). -->
<mujoco>
  <geom class="collision" name="pelvis" type="box" pos="0 0 -0.02" size="0.06 0.07 0.05" mass="2.9"/>
  <geom class="visual" type="box" pos="0 0 -0.02" size="0.059 0.069 0.049"/>
  <site name="pelvis" pos="0 0 0"/>

  <!-- left leg -->
  <body name="left_hip_pitch_link" pos="0 0.06445 -0.1027" quat="0.984807 0 -0.17365 0">
    <joint name="left_hip_pitch_joint" class="hip_knee" axis="0 1 0" range="-2.35 3.05"/>
    <geom class="visual" type="cylinder" pos="0 0.02 0" quat="0.707107 0.707107 0 0" size="0.045 0.025" mass="1.35"/>
    <body name="left_hip_roll_link" pos="0 0.0523 0">
      <joint name="left_hip_roll_joint" class="hip_knee" axis="1 0 0" range="-0.26 2.53"/>
      <geom class="visual" type="cylinder" pos="0 0 -0.03" quat="0.707107 0 0.707107 0" size="0.045 0.04" mass="1.52"/>
      <body name="left_hip_yaw_link" pos="0.01966 -0.0012139 -0.1241">
        <joint name="left_hip_yaw_joint" class="hip_knee" axis="0 0 1" range="-2.75 2.75"/>
        <geom class="collision" name="left_thigh" type="capsule" fromto="-0.008 0 -0.02 -0.07 -0.0015 -0.16" size="0.05" mass="2.3"/>
        <geom class="visual" type="capsule" fromto="-0.008 0 -0.02 -0.07 -0.0015 -0.16" size="0.049"/>
        <body name="left_knee_link" pos="-0.078292 -0.0017335 -0.177225" quat="0.967714 0 0.252052 0">
          <joint name="left_knee_joint" class="hip_knee" axis="0 1 0" range="-0.33489 2.5449"/>
          <geom class="collision" name="left_shin" type="capsule" fromto="0 0.001 -0.06 0 0.004 -0.26" size="0.04" mass="2.0"/>
          <geom class="visual" type="capsule" fromto="0 0.001 -0.06 0 0.004 -0.26" size="0.039"/>
          <body name="left_ankle_pitch_link" pos="0 0.0040687 -0.30007" quat="0.99678 0 -0.0801788 0">
            <joint name="left_ankle_pitch_joint" class="ankle" axis="0 1 0" range="-0.68 0.73"/>
            <geom class="visual" type="sphere" size="0.02" mass="0.074"/>
            <body name="left_ankle_roll_link" pos="0 0 -0.017558">
              <joint name="left_ankle_roll_joint" class="ankle" axis="1 0 0" range="-0.2618 0.2618"/>
              <geom class="collision" name="left_foot" type="box" pos="0.035 0 -0.02" size="0.11 0.035 0.0125" mass="0.61"/>
              <geom class="visual" type="box" pos="0.035 0 -0.02" size="0.11 0.035 0.0125"/>
              <site name="left_foot" pos="0.035 0 -0.0325"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>

  <!-- right leg: mirror of the left -->
  <body name="right_hip_pitch_link" pos="0 -0.06445 -0.1027" quat="0.984807 0 -0.17365 0">
    <joint name="right_hip_pitch_joint" class="hip_knee" axis="0 1 0" range="-2.35 3.05"/>
    <geom class="visual" type="cylinder" pos="0 -0.02 0" quat="0.707107 0.707107 0 0" size="0.045 0.025" mass="1.35"/>
    <body name="right_hip_roll_link" pos="0 -0.0523 0">
      <joint name="right_hip_roll_joint" class="hip_knee" axis="1 0 0" range="-2.53 0.26"/>
      <geom class="visual" type="cylinder" pos="0 0 -0.03" quat="0.707107 0 0.707107 0" size="0.045 0.04" mass="1.52"/>
      <body name="right_hip_yaw_link" pos="0.01966 0.0012139 -0.1241">
        <joint name="right_hip_yaw_joint" class="hip_knee" axis="0 0 1" range="-2.75 2.75"/>
        <geom class="collision" name="right_thigh" type="capsule" fromto="-0.008 0 -0.02 -0.07 0.0015 -0.16" size="0.05" mass="2.3"/>
        <geom class="visual" type="capsule" fromto="-0.008 0 -0.02 -0.07 0.0015 -0.16" size="0.049"/>
        <body name="right_knee_link" pos="-0.078292 0.0017335 -0.177225" quat="0.967714 0 0.252052 0">
          <joint name="right_knee_joint" class="hip_knee" axis="0 1 0" range="-0.33489 2.5449"/>
          <geom class="collision" name="right_shin" type="capsule" fromto="0 -0.001 -0.06 0 -0.004 -0.26" size="0.04" mass="2.0"/>
          <geom class="visual" type="capsule" fromto="0 -0.001 -0.06 0 -0.004 -0.26" size="0.039"/>
          <body name="right_ankle_pitch_link" pos="0 -0.0040687 -0.30007" quat="0.99678 0 -0.0801788 0">
            <joint name="right_ankle_pitch_joint" class="ankle" axis="0 1 0" range="-0.68 0.73"/>
            <geom class="visual" type="sphere" size="0.02" mass="0.074"/>
            <body name="right_ankle_roll_link" pos="0 0 -0.017558">
              <joint name="right_ankle_roll_joint" class="ankle" axis="1 0 0" range="-0.2618 0.2618"/>
              <geom class="collision" name="right_foot" type="box" pos="0.035 0 -0.02" size="0.11 0.035 0.0125" mass="0.61"/>
              <geom class="visual" type="box" pos="0.035 0 -0.02" size="0.11 0.035 0.0125"/>
              <site name="right_foot" pos="0.035 0 -0.0325"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>

  <!-- waist: yaw at the pelvis origin (reference), then roll and pitch (project's offsets) -->
  <body name="waist_yaw_link" pos="0 0 0">
    <joint name="waist_yaw_joint" class="waist_yaw" axis="0 0 1" range="-2.618 2.618"/>
    <geom class="visual" type="cylinder" pos="0 0 0.02" size="0.05 0.02" mass="0.2"/>
    <body name="waist_roll_link" pos="-0.004 0 0.044">
      <joint name="waist_roll_joint" class="waist" axis="1 0 0" range="-0.52 0.52"/>
      <geom class="visual" type="cylinder" quat="0.707107 0 0.707107 0" size="0.03 0.04" mass="0.3"/>
      <body name="torso_link" pos="0 0 0">
        <joint name="waist_pitch_joint" class="waist" axis="0 1 0" range="-0.52 0.52"/>
        <!-- Shoulder offsets are the reference's (relative to the waist-yaw frame) minus the
             waist roll offset, so the rest-pose shoulders sit where the reference puts them. -->
        <geom class="collision" name="torso" type="box" pos="0 0 0.16" size="0.07 0.1 0.14" mass="7.5"/>
        <geom class="visual" type="box" pos="0 0 0.16" size="0.069 0.099 0.139"/>
        <geom class="visual" type="capsule" fromto="0 0 0.3 0 0 0.39" size="0.03"/>
        <geom class="collision" name="head" type="sphere" pos="0.01 0 0.456" size="0.07"/>
        <geom class="visual" type="sphere" pos="0.01 0 0.456" size="0.069"/>
        <site name="head" pos="0.01 0 0.456"/>
        <site name="torso" pos="0 0 0.2"/>

        <!-- left arm; the rest pose has the upper arm down and the forearm forward -->
        <body name="left_shoulder_pitch_link" pos="0.0015 0.10396 0.21528" quat="0.990268 0.139172 0 0">
          <joint name="left_shoulder_pitch_joint" class="arm" axis="0 1 0" range="-2.9671 2.7925"/>
          <geom class="visual" type="cylinder" pos="0 0.025 0" quat="0.707107 0.707107 0 0" size="0.035 0.025" mass="0.72"/>
          <body name="left_shoulder_roll_link" pos="0 0.052 0" quat="0.990268 -0.139172 0 0">
            <joint name="left_shoulder_roll_joint" class="arm" axis="1 0 0" range="-1.5882 2.2515"/>
            <geom class="collision" name="left_upper_arm" type="capsule" fromto="-0.002 0.004 -0.03 -0.0035 0.006 -0.1" size="0.035" mass="0.64"/>
            <geom class="visual" type="capsule" fromto="-0.002 0.004 -0.03 -0.0035 0.006 -0.1" size="0.034"/>
            <body name="left_shoulder_yaw_link" pos="-0.00354 0.0062424 -0.1032">
              <joint name="left_shoulder_yaw_joint" class="arm" axis="0 0 1" range="-2.618 2.618"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 0.002 -0.07" size="0.032" mass="0.6"/>
              <body name="left_elbow_link" pos="0 0.00189 -0.0855">
                <joint name="left_elbow_joint" class="arm" axis="0 1 0" range="-0.2268 3.4208"/>
                <geom class="collision" name="left_forearm" type="capsule" fromto="0.02 0 0 0.09 0 0" size="0.03" mass="0.6"/>
                <geom class="visual" type="capsule" fromto="0.02 0 0 0.09 0 0" size="0.029"/>
                <body name="left_wrist_roll_link" pos="0.1 0 0">
                  <joint name="left_wrist_roll_joint" class="wrist" axis="1 0 0" range="-2.0943 2.0943"/>
                  <geom class="visual" type="cylinder" pos="0.019 0 0" quat="0.707107 0 0.707107 0" size="0.028 0.018" mass="0.3"/>
                  <body name="left_wrist_pitch_link" pos="0.038 0 0">
                    <joint name="left_wrist_pitch_joint" class="wrist" axis="0 1 0" range="-1.614 1.614"/>
                    <geom class="visual" type="sphere" pos="0.02 0 0" size="0.025" mass="0.25"/>
                    <body name="left_wrist_yaw_link" pos="0.046 0 0">
                      <joint name="left_wrist_yaw_joint" class="wrist" axis="0 0 1" range="-1.614 1.614"/>
                      <geom class="collision" name="left_hand" type="box" pos="0.045 0 0" size="0.045 0.02 0.04" mass="0.5"/>
                      <geom class="visual" type="box" pos="0.045 0 0" size="0.044 0.019 0.039"/>
                      <site name="left_hand" pos="0.036 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>

        <!-- right arm: mirror of the left -->
        <body name="right_shoulder_pitch_link" pos="0.0015 -0.10396 0.21528" quat="0.990268 -0.139172 0 0">
          <joint name="right_shoulder_pitch_joint" class="arm" axis="0 1 0" range="-2.9671 2.7925"/>
          <geom class="visual" type="cylinder" pos="0 -0.025 0" quat="0.707107 0.707107 0 0" size="0.035 0.025" mass="0.72"/>
          <body name="right_shoulder_roll_link" pos="0 -0.052 0" quat="0.990268 0.139172 0 0">
            <joint name="right_shoulder_roll_joint" class="arm" axis="1 0 0" range="-2.2515 1.5882"/>
            <geom class="collision" name="right_upper_arm" type="capsule" fromto="-0.002 -0.004 -0.03 -0.0035 -0.006 -0.1" size="0.035" mass="0.64"/>
            <geom class="visual" type="capsule" fromto="-0.002 -0.004 -0.03 -0.0035 -0.006 -0.1" size="0.034"/>
            <body name="right_shoulder_yaw_link" pos="-0.00354 -0.0062424 -0.1032">
              <joint name="right_shoulder_yaw_joint" class="arm" axis="0 0 1" range="-2.618 2.618"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 -0.002 -0.07" size="0.032" mass="0.6"/>
              <body name="right_elbow_link" pos="0 -0.00189 -0.0855">
                <joint name="right_elbow_joint" class="arm" axis="0 1 0" range="-0.2268 3.4208"/>
                <geom class="collision" name="right_forearm" type="capsule" fromto="0.02 0 0 0.09 0 0" size="0.03" mass="0.6"/>
                <geom class="visual" type="capsule" fromto="0.02 0 0 0.09 0 0" size="0.029"/>
                <body name="right_wrist_roll_link" pos="0.1 0 0">
                  <joint name="right_wrist_roll_joint" class="wrist" axis="1 0 0" range="-2.0943 2.0943"/>
                  <geom class="visual" type="cylinder" pos="0.019 0 0" quat="0.707107 0 0.707107 0" size="0.028 0.018" mass="0.3"/>
                  <body name="right_wrist_pitch_link" pos="0.038 0 0">
                    <joint name="right_wrist_pitch_joint" class="wrist" axis="0 1 0" range="-1.614 1.614"/>
                    <geom class="visual" type="sphere" pos="0.02 0 0" size="0.025" mass="0.25"/>
                    <body name="right_wrist_yaw_link" pos="0.046 0 0">
                      <joint name="right_wrist_yaw_joint" class="wrist" axis="0 0 1" range="-1.614 1.614"/>
                      <geom class="collision" name="right_hand" type="box" pos="0.045 0 0" size="0.045 0.02 0.04" mass="0.5"/>
                      <geom class="visual" type="box" pos="0.045 0 0" size="0.044 0.019 0.039"/>
                      <site name="right_hand" pos="0.036 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
