# gaitwise_msgs/msg/GaitStatus: what the robot executes, published at 10 Hz and at once
# after it applied a command (default topic /gaitwise/status).
builtin_interfaces/Time stamp  # the robot's clock
uint32 ack_seq                 # seq of the latest command applied (0: none yet)
string gait                    # the gait the legs walk now
float32 fc_hz
string mode                    # walk | swim
bool halted                    # the legs stand
bool deadman                   # the dead-man fired: the robot holds its safe gait
float32 heard_age_s            # since the robot last heard the console (-1: never); the
                               # console takes ack_seq as its own only once this says the
                               # robot heard it (a restarted console counts from 1 again)
uint32 heartbeats              # console messages heard in total
