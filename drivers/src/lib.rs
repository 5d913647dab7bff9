//! symoflow-drivers: actuator outputs behind narrow traits (Dynamixel protocol 2.0, CAN motor
//! codecs with SocketCAN / SLCAN transports, zenoh / ROS 2 JointState) and recording fakes.
//! Units: rad, rad/s, N m. Filled by the drivers issue.
