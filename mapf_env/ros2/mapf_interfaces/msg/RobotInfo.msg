int64 id
int64 step
int64 robot_id
int64 bucket
float64 optimal_length
mapf_interfaces/Position position
mapf_interfaces/CheckpointInfo[] checkpoints
