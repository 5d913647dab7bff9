<!-- G1-class humanoid (29 DoF), free-floating base (the pelvis carries a free joint). -->
<mujoco model="g1">
  <include file="g1_common.xml"/>
  <worldbody>
    <body name="pelvis" pos="0 0 0.755" childclass="g1">
      <freejoint name="root"/>
      <include file="g1_body.xml"/>
    </body>
  </worldbody>
</mujoco>
