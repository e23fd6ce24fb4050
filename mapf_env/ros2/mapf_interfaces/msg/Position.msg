int64 pos_x
int64 pos_y
float64 theta
