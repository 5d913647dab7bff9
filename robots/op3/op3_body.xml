<!-- OP3-class body tree below the torso (body_link). Included inside body_link by op3.xml and
     op3_fixed.xml. Offsets and axes: the reference table; the right side mirrors the left
     (y negated). The torso's own frame: x forward, y left, z up. -->
<mujoco>
  <geom class="collision" name="torso" type="box" pos="-0.01 0 0.0625" size="0.045 0.05 0.0625" mass="1.35"/>
  <geom class="visual" type="box" pos="-0.01 0 0.0625" size="0.044 0.049 0.0615"/>
  <site name="torso" pos="0 0 0.06"/>

  <body name="head_pan_link" pos="-0.001 0 0.1365">
    <joint name="head_pan" axis="0 0 1" range="-1.8 1.8"/>
    <geom class="visual" type="box" pos="0 0 0.012" size="0.012 0.018 0.014" mass="0.03"/>
    <body name="head_tilt_link" pos="0.01 0.019 0.0285">
      <joint name="head_tilt" axis="0 -1 0" range="-1.0 1.0"/>
      <geom class="collision" name="head" type="sphere" pos="0 -0.019 0.035" size="0.05" mass="0.15"/>
      <geom class="visual" type="sphere" pos="0 -0.019 0.035" size="0.049"/>
      <site name="head" pos="0 -0.019 0.035"/>
    </body>
  </body>

  <!-- left arm: in the rest pose the arm points sideways (+y) -->
  <body name="l_sho_pitch_link" pos="-0.001 0.06 0.111">
    <joint name="l_sho_pitch" axis="0 1 0" range="-3.1 3.1"/>
    <geom class="visual" type="box" pos="0 0.012 0" size="0.012 0.012 0.012" mass="0.01"/>
    <body name="l_sho_roll_link" pos="0.019 0.0285 -0.01">
      <joint name="l_sho_roll" axis="-1 0 0" range="-1.75 1.75"/>
      <geom class="collision" name="l_upper_arm" type="capsule" fromto="0 0.01 0 0 0.085 0" size="0.018" mass="0.18"/>
      <geom class="visual" type="capsule" fromto="0 0.01 0 0 0.085 0" size="0.017"/>
      <body name="l_el_link" pos="0 0.0904 -0.0001">
        <joint name="l_el" axis="1 0 0" range="-2.0 2.0"/>
        <geom class="collision" name="l_forearm" type="capsule" fromto="0 0.012 0 0 0.115 0" size="0.015" mass="0.04"/>
        <geom class="visual" type="capsule" fromto="0 0.012 0 0 0.115 0" size="0.014"/>
        <site name="l_hand" pos="0 0.13 0"/>
      </body>
    </body>
  </body>

  <!-- right arm: mirror of the left -->
  <body name="r_sho_pitch_link" pos="-0.001 -0.06 0.111">
    <joint name="r_sho_pitch" axis="0 -1 0" range="-3.1 3.1"/>
    <geom class="visual" type="box" pos="0 -0.012 0" size="0.012 0.012 0.012" mass="0.01"/>
    <body name="r_sho_roll_link" pos="0.019 -0.0285 -0.01">
      <joint name="r_sho_roll" axis="-1 0 0" range="-1.75 1.75"/>
      <geom class="collision" name="r_upper_arm" type="capsule" fromto="0 -0.01 0 0 -0.085 0" size="0.018" mass="0.18"/>
      <geom class="visual" type="capsule" fromto="0 -0.01 0 0 -0.085 0" size="0.017"/>
      <body name="r_el_link" pos="0 -0.0904 -0.0001">
        <joint name="r_el" axis="1 0 0" range="-2.0 2.0"/>
        <geom class="collision" name="r_forearm" type="capsule" fromto="0 -0.012 0 0 -0.115 0" size="0.015" mass="0.04"/>
        <geom class="visual" type="capsule" fromto="0 -0.012 0 0 -0.115 0" size="0.014"/>
        <site name="r_hand" pos="0 -0.13 0"/>
      </body>
    </body>
  </body>

  <!-- left leg: knee flexion is positive on the left (axis +y), negative on the right -->
  <body name="l_hip_yaw_link" pos="0 0.035 0">
    <joint name="l_hip_yaw" axis="0 0 -1" range="-1.0 1.0"/>
    <geom class="visual" type="box" pos="0 0 -0.012" size="0.012 0.012 0.01" mass="0.01"/>
    <body name="l_hip_roll_link" pos="-0.024 0 -0.0285">
      <joint name="l_hip_roll" axis="-1 0 0" range="-0.8 0.8"/>
      <geom class="visual" type="box" pos="0.024 0.01 0" size="0.022 0.018 0.016" mass="0.18"/>
      <body name="l_hip_pitch_link" pos="0.0241 0.019 0">
        <joint name="l_hip_pitch" axis="0 1 0" range="-1.6 1.6"/>
        <geom class="collision" name="l_thigh" type="capsule" fromto="0 0 -0.012 0 0 -0.098" size="0.02" mass="0.115"/>
        <geom class="visual" type="capsule" fromto="0 0 -0.012 0 0 -0.098" size="0.019"/>
        <body name="l_knee_link" pos="0 0 -0.11015">
          <joint name="l_knee" axis="0 1 0" range="-0.1 2.4"/>
          <geom class="collision" name="l_shin" type="capsule" fromto="0 0 -0.012 0 0 -0.095" size="0.018" mass="0.04"/>
          <geom class="visual" type="capsule" fromto="0 0 -0.012 0 0 -0.095" size="0.017"/>
          <body name="l_ank_pitch_link" pos="0 0 -0.11">
            <joint name="l_ank_pitch" axis="0 -1 0" range="-1.2 1.2"/>
            <geom class="visual" type="box" pos="0 0.0 0" size="0.014 0.016 0.012" mass="0.18"/>
            <body name="l_ank_roll_link" pos="-0.0241 -0.019 0">
              <joint name="l_ank_roll" axis="1 0 0" range="-0.8 0.8"/>
              <geom class="collision" name="l_foot" type="box" pos="0.024 0.013 -0.0265" size="0.0635 0.028 0.004" mass="0.07"/>
              <geom class="visual" type="box" pos="0.024 0.013 -0.0265" size="0.0635 0.028 0.004"/>
              <site name="l_foot" pos="0.024 0.013 -0.0305"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>

  <!-- right leg: mirror of the left; hip pitch and knee axis 0 -1 0, ankle pitch 0 1 0 -->
  <body name="r_hip_yaw_link" pos="0 -0.035 0">
    <joint name="r_hip_yaw" axis="0 0 -1" range="-1.0 1.0"/>
    <geom class="visual" type="box" pos="0 0 -0.012" size="0.012 0.012 0.01" mass="0.01"/>
    <body name="r_hip_roll_link" pos="-0.024 0 -0.0285">
      <joint name="r_hip_roll" axis="-1 0 0" range="-0.8 0.8"/>
      <geom class="visual" type="box" pos="0.024 -0.01 0" size="0.022 0.018 0.016" mass="0.18"/>
      <body name="r_hip_pitch_link" pos="0.0241 -0.019 0">
        <joint name="r_hip_pitch" axis="0 -1 0" range="-1.6 1.6"/>
        <geom class="collision" name="r_thigh" type="capsule" fromto="0 0 -0.012 0 0 -0.098" size="0.02" mass="0.115"/>
        <geom class="visual" type="capsule" fromto="0 0 -0.012 0 0 -0.098" size="0.019"/>
        <body name="r_knee_link" pos="0 0 -0.11015">
          <joint name="r_knee" axis="0 -1 0" range="-2.4 0.1"/>
          <geom class="collision" name="r_shin" type="capsule" fromto="0 0 -0.012 0 0 -0.095" size="0.018" mass="0.04"/>
          <geom class="visual" type="capsule" fromto="0 0 -0.012 0 0 -0.095" size="0.017"/>
          <body name="r_ank_pitch_link" pos="0 0 -0.11">
            <joint name="r_ank_pitch" axis="0 1 0" range="-1.2 1.2"/>
            <geom class="visual" type="box" pos="0 0.0 0" size="0.014 0.016 0.012" mass="0.18"/>
            <body name="r_ank_roll_link" pos="-0.0241 0.019 0">
              <joint name="r_ank_roll" axis="1 0 0" range="-0.8 0.8"/>
              <geom class="collision" name="r_foot" type="box" pos="0.024 -0.013 -0.0265" size="0.0635 0.028 0.004" mass="0.07"/>
              <geom class="visual" type="box" pos="0.024 -0.013 -0.0265" size="0.0635 0.028 0.004"/>
              <site name="r_foot" pos="0.024 -0.013 -0.0305"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
