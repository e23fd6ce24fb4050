"""The thesis's ROS 2 interface on the real wire, without a ROS 2 installation (the ros2 extra).

* :mod:`~mapf_env.ros2.messages` — the ``mapf_interfaces`` messages as Cyclone DDS types with
  ROS 2's names (``mapf_interfaces::msg::dds_::MAPFInstance_`` on ``rt/mapf_instance_info``);
  :mod:`~mapf_env.ros2.cdr` — their fast CDR codec; :mod:`~mapf_env.ros2.interfaces` — the ROS 2
  interface package itself (``mapf_interfaces/``: package.xml, CMakeLists.txt, msg/*.msg).
* :mod:`~mapf_env.ros2.convert` — the one place where ``pos_x`` / ``pos_y`` meet ``(row, col)``.
* :mod:`~mapf_env.ros2.dds` — participants, ROS 2 default QoS, loopback-only discovery.
* the nodes: :mod:`~mapf_env.ros2.planner_node`, :mod:`~mapf_env.ros2.sim_node`,
  :mod:`~mapf_env.ros2.controller_node` (``mapf-env ros2 planner|sim|controller``).
* :mod:`~mapf_env.ros2.bag` — episodes as rosbag2 files (MCAP) and back.

Nothing outside this package imports it; importing this package itself loads no DDS library.
See docs/ros2.md.
"""
