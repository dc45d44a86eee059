# The two occlusion maps DAC produces for a pair of consecutive frames.
#
# Published with the same header, previous_stamp and sequence numbers as the Correspondences
# message of the same pair; the state arrays are parallel to that message's keypoint arrays
# (and the keypoints are repeated here, so this message can be used on its own).

# State of one keypoint after matching. OCCLUDED and OUT_OF_VIEW: not visible in the other
# frame (a tracker drops both; a moving-object detector wants OCCLUDED). The matches' local
# motion carries each unmatched feature into the other frame (dac_ros.visibility): landing
# outside it is OUT_OF_VIEW; inside, the feature is UNCONFIRMED if the neighbourhood there
# correlates with its own (occlusion.visible_ncc) or, where the correlation is blind (beyond
# a frame, at a depth edge, a texture too fine), the way back ends where it started, else
# OCCLUDED. DAC's own "no winner inside the delta-hypersphere" is previous_winner /
# current_winner -1.
# OCCLUDED: hidden: where it would be in the other frame, a nearer surface is.
uint8 OCCLUDED = 0
# MATCHED: the feature is part of an accepted match (confirmed by both maps).
uint8 MATCHED = 1
# UNCONFIRMED: visible in the other frame, but in no accepted match: DAC found no winner for
#              it (its attributes changed, or its counterpart was not detected), the two
#              maps did not agree on its match when DAC stopped, or a geometric check dropped
#              its match: the parallax check (prior.parallax), the coherence check
#              (refine.coherence_px: it moved otherwise than its neighbours) or the
#              refinement (refine.model); or the pair had fewer than 8 matches, which carry
#              nothing: then no feature is said to be hidden.
uint8 UNCONFIRMED = 2
# OUT_OF_VIEW: outside the other frame's view: for a previous keypoint, it left the view; for a
#              current one, it came into view.
uint8 OUT_OF_VIEW = 3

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

# Per previous keypoint: OCCLUDED, MATCHED, UNCONFIRMED or OUT_OF_VIEW (occlusion map of frame 1).
uint8[] previous_state
# Per current keypoint: OCCLUDED, MATCHED, UNCONFIRMED or OUT_OF_VIEW (occlusion map of frame 2).
uint8[] current_state
# Per previous keypoint: index of its DAC winner among the current keypoints, -1 if occluded
# (the paper's state variable, 0-based).
int32[] previous_winner
# Per current keypoint: index of its DAC winner among the previous keypoints, -1 if occluded.
int32[] current_winner
