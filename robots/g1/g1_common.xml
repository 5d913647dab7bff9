<!-- G1-class humanoid (29 DoF): compiler settings, default classes and actuators shared by
     g1.xml (free base) and g1_fixed.xml (fixed base). Actuator gains, torque limits (those of
     the MIT-mode motor models in driver.toml) and joint damping/armature/friction are the
     project's own plausible values (see robots/README.md). -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>

  <default>
    <default class="g1">
      <joint type="hinge" damping="1" armature="0.01" frictionloss="0.1"/>
      <position inheritrange="1"/>
      <site type="sphere" size="0.015" rgba="1 0.2 0.2 1" group="4"/>
      <geom density="0"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="collision">
        <geom contype="1" conaffinity="1" group="3" rgba="0.6 0.7 0.9 0.4" friction="1 0.005 0.0001"/>
      </default>
      <!-- Actuator classes by motor model: DM8009 (54 N m), DM4340 (28 N m), DM4310 (10 N m). -->
      <default class="hip_knee">
        <joint damping="2" armature="0.05" frictionloss="0.2"/>
        <position kp="200" forcerange="-54 54"/>
      </default>
      <default class="ankle">
        <joint damping="1" armature="0.03" frictionloss="0.1"/>
        <position kp="400" forcerange="-28 28"/>
      </default>
      <default class="waist_yaw">
        <joint damping="2" armature="0.05" frictionloss="0.2"/>
        <position kp="200" forcerange="-54 54"/>
      </default>
      <default class="waist">
        <joint damping="2" armature="0.03" frictionloss="0.2"/>
        <position kp="150" forcerange="-28 28"/>
      </default>
      <default class="arm">
        <joint damping="1" armature="0.03" frictionloss="0.1"/>
        <position kp="60" forcerange="-28 28"/>
      </default>
      <default class="wrist">
        <joint damping="0.5" armature="0.01" frictionloss="0.05"/>
        <position kp="20" forcerange="-10 10"/>
      </default>
    </default>
  </default>

  <contact>
    <!-- The waist's three joints sit inside one housing: pelvis and torso shells may touch at
         large waist angles without the real robot colliding. -->
    <exclude body1="pelvis" body2="torso_link"/>
    <exclude body1="pelvis" body2="left_hip_yaw_link"/>
    <exclude body1="pelvis" body2="right_hip_yaw_link"/>
    <exclude body1="left_hip_pitch_link" body2="left_hip_yaw_link"/>
    <exclude body1="right_hip_pitch_link" body2="right_hip_yaw_link"/>
    <exclude body1="left_hip_yaw_link" body2="left_ankle_pitch_link"/>
    <exclude body1="right_hip_yaw_link" body2="right_ankle_pitch_link"/>
    <exclude body1="left_knee_link" body2="left_ankle_roll_link"/>
    <exclude body1="right_knee_link" body2="right_ankle_roll_link"/>
    <exclude body1="torso_link" body2="left_shoulder_roll_link"/>
    <exclude body1="torso_link" body2="right_shoulder_roll_link"/>
    <exclude body1="left_shoulder_roll_link" body2="left_elbow_link"/>
    <exclude body1="right_shoulder_roll_link" body2="right_elbow_link"/>
    <exclude body1="left_elbow_link" body2="left_wrist_pitch_link"/>
    <exclude body1="right_elbow_link" body2="right_wrist_pitch_link"/>
    <exclude body1="left_elbow_link" body2="left_wrist_yaw_link"/>
    <exclude body1="right_elbow_link" body2="right_wrist_yaw_link"/>
  </contact>

  <actuator>
    <position class="hip_knee" name="left_hip_pitch" joint="left_hip_pitch_joint"/>
    <position class="hip_knee" name="left_hip_roll" joint="left_hip_roll_joint"/>
    <position class="hip_knee" name="left_hip_yaw" joint="left_hip_yaw_joint"/>
    <position class="hip_knee" name="left_knee" joint="left_knee_joint"/>
    <position class="ankle" name="left_ankle_pitch" joint="left_ankle_pitch_joint"/>
    <position class="ankle" name="left_ankle_roll" joint="left_ankle_roll_joint"/>
    <position class="hip_knee" name="right_hip_pitch" joint="right_hip_pitch_joint"/>
    <position class="hip_knee" name="right_hip_roll" joint="right_hip_roll_joint"/>
    <position class="hip_knee" name="right_hip_yaw" joint="right_hip_yaw_joint"/>
    <position class="hip_knee" name="right_knee" joint="right_knee_joint"/>
    <position class="ankle" name="right_ankle_pitch" joint="right_ankle_pitch_joint"/>
    <position class="ankle" name="right_ankle_roll" joint="right_ankle_roll_joint"/>
    <position class="waist_yaw" name="waist_yaw" joint="waist_yaw_joint"/>
    <position class="waist" name="waist_roll" joint="waist_roll_joint"/>
    <position class="waist" name="waist_pitch" joint="waist_pitch_joint"/>
    <position class="arm" name="left_shoulder_pitch" joint="left_shoulder_pitch_joint"/>
    <position class="arm" name="left_shoulder_roll" joint="left_shoulder_roll_joint"/>
    <position class="arm" name="left_shoulder_yaw" joint="left_shoulder_yaw_joint"/>
    <position class="arm" name="left_elbow" joint="left_elbow_joint"/>
    <position class="wrist" name="left_wrist_roll" joint="left_wrist_roll_joint"/>
    <position class="wrist" name="left_wrist_pitch" joint="left_wrist_pitch_joint"/>
    <position class="wrist" name="left_wrist_yaw" joint="left_wrist_yaw_joint"/>
    <position class="arm" name="right_shoulder_pitch" joint="right_shoulder_pitch_joint"/>
    <position class="arm" name="right_shoulder_roll" joint="right_shoulder_roll_joint"/>
    <position class="arm" name="right_shoulder_yaw" joint="right_shoulder_yaw_joint"/>
    <position class="arm" name="right_elbow" joint="right_elbow_joint"/>
    <position class="wrist" name="right_wrist_roll" joint="right_wrist_roll_joint"/>
    <position class="wrist" name="right_wrist_pitch" joint="right_wrist_pitch_joint"/>
    <position class="wrist" name="right_wrist_yaw" joint="right_wrist_yaw_joint"/>
  </actuator>
</mujoco>
