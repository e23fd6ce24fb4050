int64 step
int64 robot_id
mapf_interfaces/Position[] path
