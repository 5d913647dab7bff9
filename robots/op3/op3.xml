<!-- OP3-class servo humanoid, free-floating base (the torso, body_link, carries a free joint). -->
<mujoco model="op3">
  <include file="op3_common.xml"/>
  <worldbody>
    <body name="body_link" pos="0 0 0.3" childclass="op3">
      <freejoint name="root"/>
      <include file="op3_body.xml"/>
    </body>
  </worldbody>
</mujoco>
