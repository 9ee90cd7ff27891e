# footprobe.v1.SessionInfo, generated from schemas/footprobe/v1 by logformat.rosmsg: do not edit
std_msgs/Header header
string session_id
string software_version
string git_commit
string rig_kind
string terrain
string command
string hostname
string schema_version
uint64 seed
