"""``rapt serve``: the monitor live on the robot's own DDS bus (Unitree SDK 2, Cyclone DDS).

Needs the ``dds`` extra (``pip install 'rapt-monitor[dds]'``); nothing else in rapt imports this
package. Modules:

- :mod:`rapt.serve.idl`: the ``unitree_hg`` message types (LowState_, LowCmd_, IMUState_,
  MotorState_, MotorCmd_), rapt's Verdict_ and Alarm_, and the ROS 2 types rapt publishes;
- :mod:`rapt.serve.codec`: fast fixed-layout (de)serialisation and Unitree's CRC;
- :mod:`rapt.serve.g1`: the G1 topics -> the monitor's observation, through a robot_io mapping;
- :mod:`rapt.serve.server`: the served monitor, its watchdog and the safety action;
- :mod:`rapt.serve.dds`: participant, QoS and raw sample I/O.

See docs/robot_io.md, section "Live on the G1's DDS bus".
"""
