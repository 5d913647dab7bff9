<!-- OP3-class servo humanoid with a fixed base: no free joint, the torso is welded to the world at
     its standing height (0.3 m, soles 2 cm above the floor so the feet never touch it). -->
<mujoco model="op3_fixed">
  <include file="op3_common.xml"/>
  <worldbody>
    <body name="body_link" pos="0 0 0.3" childclass="op3">
      <include file="op3_body.xml"/>
    </body>
  </worldbody>
</mujoco>
