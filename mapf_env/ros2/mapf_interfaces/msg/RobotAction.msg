int64 id
int64 step
int64 robot_id
int16 move_x
int16 move_y
float64 rotate
mapf_interfaces/PathInfo path
