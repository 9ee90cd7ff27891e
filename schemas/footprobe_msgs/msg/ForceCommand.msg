# footprobe.v1.ForceCommand, generated from schemas/footprobe/v1 by logformat.rosmsg: do not edit
std_msgs/Header header
uint32 probe_id
float64 fx
float64 fy
float64 fz
