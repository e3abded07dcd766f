# gaitwise_msgs/msg/GaitCommand: the console's gait command to the robot.
#
# Sent on the command topic (default /gaitwise/command) when the operator or the pipeline
# commands a gait, and repeated at 5 Hz as the dead-man heartbeat (heartbeat = true): a
# robot that missed a command gets it from the next heartbeat. The robot applies a message
# whose seq is above the last it applied, and reports ack_seq on its status topic.
uint8 KIND_GAIT=1
uint8 KIND_HALT=2
uint8 KIND_RESUME=3

builtin_interfaces/Time stamp  # the console's clock when sent
uint32 seq                     # the command's sequence number (1, 2, ...)
uint8 kind                     # KIND_GAIT, KIND_HALT or KIND_RESUME
string gait                    # catalogue name (A, B, swim, ...); the gait to walk or keep
float32 fc_hz                  # the gait's leg cycle frequency, Hz
string mode                    # walk | swim
string reason                  # why, as the operator or the pipeline said
bool heartbeat                 # a 5 Hz repeat of the latest command, not a new one
uint32 heartbeat_seq           # counts every message sent, heartbeats included
                               # (from 1: a robot seeing it go back has a new
                               # console, whose seq starts over too)
