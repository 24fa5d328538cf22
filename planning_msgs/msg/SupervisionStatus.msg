# The trajectory supervision's verdict on one reference, published every
# cycle. On failure no supervised trajectory is published; this status pairs
# with the reference through reference_sequence_number.

uint8 INIT_FROM_PREVIOUS_PLAN=0   # initial state interpolated on the previous output
uint8 INIT_FROM_VEHICLE_STATE=1   # replanned from the measured state

std_msgs/Header header
uint64 reference_sequence_number  # Trajectory.sequence_number of the reference answered
uint8 reference_source             # Trajectory.SOURCE_* of that reference (LEARNED_REFERENCE, FALLBACK, ...);
                                  # the switch applies its learned-planner rules only to a learned one
uint64 output_sequence_number     # sequence_number of the supervised trajectory; 0 on failure
bool success
string solver_status              # the solver's own return status
int32 iterations
float64 solve_time                # s, wall clock of the solve
bool realtime_budget_exceeded     # the solve took longer than the real-time budget
uint8 initialization

# Per constraint group, re-evaluated on the output by independent code.
string[] constraint_groups
float64[] max_violation           # in the group's unit; 0 when satisfied
float64[] max_slack               # slack used by soft constraints; 0 for hard groups

string reason                     # human-readable; empty on success
