# Which trajectory the switch selected this cycle, and why.

uint16 REASON_SUPERVISED_OK=0
uint16 REASON_SUPERVISED_MISSING=1
uint16 REASON_SUPERVISED_STALE=2
uint16 REASON_SUPERVISED_INVALID=3
uint16 REASON_SUPERVISION_FAILED=4
uint16 REASON_STATUS_MISSING=5
uint16 REASON_STATUS_MISMATCH=6     # status answers another sequence number
uint16 REASON_HYSTERESIS=7          # supervised good again, not yet for N cycles
uint16 REASON_RULE=8                # a pluggable rule (geofence, competence) vetoed the supervised plan
uint16 REASON_FALLBACK_SAFE_STOP=9  # the fallback itself reports a safe stop
uint16 REASON_BOTH_INVALID=10       # nothing published; ERROR raised

std_msgs/Header header
uint8 selected_source               # Trajectory.SOURCE_*; SOURCE_UNKNOWN when nothing was published
uint64 selected_sequence_number
uint16 reason_code
string reason                       # human-readable

# Freshness of every input, index-aligned.
string[] input_names
float64[] input_ages                # s, node clock - stamp; +inf when never received
