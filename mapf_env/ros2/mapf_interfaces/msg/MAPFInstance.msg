int64 id
int64 step
mapf_interfaces/MapInfo map
mapf_interfaces/RobotInfo[] robots
