# footprobe.v1.ExploreChoice, generated from schemas/footprobe/v1 by logformat.rosmsg: do not edit
std_msgs/Header header
uint32 index
string foothold_id
string strategy
float64 score
float64 target_x
float64 target_y
float64 target_z
float64 predicted_mu_f
uint32 candidates
float64 decision_time_s
string model
