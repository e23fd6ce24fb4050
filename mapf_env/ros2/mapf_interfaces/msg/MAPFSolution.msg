int64 id
int64 step
string name_algorithm
mapf_interfaces/PathInfo[] paths
mapf_interfaces/StatisticInfo statistics
