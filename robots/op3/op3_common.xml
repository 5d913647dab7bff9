<!-- OP3-class servo humanoid: compiler settings, default classes and actuators shared by
     op3.xml (free base) and op3_fixed.xml (fixed base). Kinematics, masses and actuator
     parameters follow the project's robot reference; joint ranges and link shapes are the
     project's own (see robots/README.md). -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>

  <default>
    <default class="op3">
      <!-- XM430-W350 servo: joint damping, rotor armature and friction loss from the reference. -->
      <joint type="hinge" damping="1.084" armature="0.045" frictionloss="0.03"/>
      <position kp="21.1" ctrlrange="-3.14159 3.14159" forcerange="-5 5"/>
      <site type="sphere" size="0.008" rgba="1 0.2 0.2 1" group="4"/>
      <!-- Each body carries its mass on exactly one geom (explicit mass=); all others weigh 0. -->
      <geom density="0"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="collision">
        <geom contype="1" conaffinity="1" group="3" rgba="0.6 0.7 0.9 0.4" friction="1 0.005 0.0001"/>
      </default>
    </default>
  </default>

  <contact>
    <!-- The ankle's servo bracket keeps the shin clear of the foot; the capsules overlap near
         the pitch limit, which the real robot cannot reach. -->
    <exclude body1="l_knee_link" body2="l_ank_roll_link"/>
    <exclude body1="r_knee_link" body2="r_ank_roll_link"/>
  </contact>

  <actuator>
    <position class="op3" name="r_sho_pitch" joint="r_sho_pitch"/>
    <position class="op3" name="l_sho_pitch" joint="l_sho_pitch"/>
    <position class="op3" name="r_sho_roll" joint="r_sho_roll"/>
    <position class="op3" name="l_sho_roll" joint="l_sho_roll"/>
    <position class="op3" name="r_el" joint="r_el"/>
    <position class="op3" name="l_el" joint="l_el"/>
    <position class="op3" name="r_hip_yaw" joint="r_hip_yaw"/>
    <position class="op3" name="l_hip_yaw" joint="l_hip_yaw"/>
    <position class="op3" name="r_hip_roll" joint="r_hip_roll"/>
    <position class="op3" name="l_hip_roll" joint="l_hip_roll"/>
    <position class="op3" name="r_hip_pitch" joint="r_hip_pitch"/>
    <position class="op3" name="l_hip_pitch" joint="l_hip_pitch"/>
    <position class="op3" name="r_knee" joint="r_knee"/>
    <position class="op3" name="l_knee" joint="l_knee"/>
    <position class="op3" name="r_ank_pitch" joint="r_ank_pitch"/>
    <position class="op3" name="l_ank_pitch" joint="l_ank_pitch"/>
    <position class="op3" name="r_ank_roll" joint="r_ank_roll"/>
    <position class="op3" name="l_ank_roll" joint="l_ank_roll"/>
    <position class="op3" name="head_pan" joint="head_pan"/>
    <position class="op3" name="head_tilt" joint="head_tilt"/>
  </actuator>
</mujoco>
