# The two occlusion maps DAC produces for a pair of consecutive frames.
#
# Published with the same header, previous_stamp and sequence numbers as the Correspondences
# message of the same pair; the state arrays are parallel to that message's keypoint arrays
# (and the keypoints are repeated here, so this message can be used on its own).

# State of one keypoint after matching.
# OCCLUDED: DAC found no winner inside the delta-hypersphere; the feature has no
#           counterpart in the other frame.
uint8 OCCLUDED = 0
# MATCHED: the feature is part of an accepted match (confirmed by both maps).
uint8 MATCHED = 1
# UNCONFIRMED: not occluded, but in no accepted match: the two maps did not agree on its match
#              when DAC stopped (converged is false in the Correspondences message), or a
#              geometric check dropped its match: the parallax check (prior.parallax, where
#              the alignment shows depth) or the optional refinement (refine.model).
uint8 UNCONFIRMED = 2

# Stamp and frame_id of the current image.
std_msgs/Header header
# Stamp of the previous image.
builtin_interfaces/Time previous_stamp
# Sequence numbers of the two frames (see Correspondences).
uint64 previous_sequence
uint64 current_sequence

# Keypoints of the previous frame, pixels (x = column, y = row).
float32[] previous_x
float32[] previous_y
# Keypoints of the current frame, pixels (x = column, y = row).
float32[] current_x
float32[] current_y

# Per previous keypoint: OCCLUDED, MATCHED or UNCONFIRMED (occlusion map of frame 1).
uint8[] previous_state
# Per current keypoint: OCCLUDED, MATCHED or UNCONFIRMED (occlusion map of frame 2).
uint8[] current_state
# Per previous keypoint: index of its DAC winner among the current keypoints, -1 if occluded
# (the paper's state variable, 0-based).
int32[] previous_winner
# Per current keypoint: index of its DAC winner among the previous keypoints, -1 if occluded.
int32[] current_winner
