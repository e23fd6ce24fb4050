int64 id
int64 step
int64 number_robots
int64 size_x
int64 size_y
mapf_interfaces/Position[] blocked
