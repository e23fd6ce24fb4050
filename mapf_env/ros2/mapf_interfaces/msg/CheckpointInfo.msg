bool visited
mapf_interfaces/Position position
