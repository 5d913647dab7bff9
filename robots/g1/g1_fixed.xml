<!-- G1-class humanoid with a fixed base: no free joint, the pelvis is welded to the world at its
     standing height (0.755 m, soles a few millimetres above the floor). -->
<mujoco model="g1_fixed">
  <include file="g1_common.xml"/>
  <worldbody>
    <body name="pelvis" pos="0 0 0.755" childclass="g1">
      <include file="g1_body.xml"/>
    </body>
  </worldbody>
</mujoco>
