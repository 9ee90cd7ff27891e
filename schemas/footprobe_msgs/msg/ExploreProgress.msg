# footprobe.v1.ExploreProgress, generated from schemas/footprobe/v1 by logformat.rosmsg: do not edit
std_msgs/Header header
uint32 probes
uint32 labelled
float64 mae
string mae_kind
float64 map_change
float64 mae_holdout
float64 interval_half_width
float64 interval_covers
