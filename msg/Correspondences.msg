# Feature correspondences found by DAC between two consecutive frames of one image topic.
#
# Frame 1 is the previous image, frame 2 the current one. Keypoints are SUSAN features in
# pixel coordinates of the original (full-resolution) image: x = column, y = row, origin at
# the centre of the top-left pixel. Arrays named previous_* / current_* are parallel: entry i
# of previous_x and previous_y is keypoint i of the previous frame. The OcclusionMaps message
# published for the same pair carries the same header and sequence numbers.

# Stamp and frame_id of the current image (copied from its sensor_msgs/Image header).
std_msgs/Header header
# Stamp of the previous image (header.stamp of the frame the current one was matched against).
builtin_interfaces/Time previous_stamp
# Sequence numbers of the two frames: count of frames the matcher accepted since it started,
# starting at 0. They keep counting across resets.
uint64 previous_sequence
uint64 current_sequence
# True when the matcher was reset (size change, time jump, ~/reset) since the last message
# was published, i.e. frames before previous_sequence are not linked to this pair.
bool reset_before

# Size of both images in pixels.
uint32 image_width
uint32 image_height

# Keypoints of the previous frame, pixels (x = column, y = row).
float32[] previous_x
float32[] previous_y
# Keypoints of the current frame, pixels (x = column, y = row).
float32[] current_x
float32[] current_y

# With a sensor_msgs/CameraInfo on the image's sibling topic camera_info: the keypoints'
# undistorted normalised coordinates (X/Z, Y/Z of each ray, dimensionless), parallel to the
# pixel arrays above, and the CameraInfo distortion_model used (plumb_bob,
# rational_polynomial or equidistant). Both frames use the camera_info of the current
# image's stamp (else the latest received). Without camera_info: empty arrays, empty model.
string camera_model
float32[] previous_normalized_x
float32[] previous_normalized_y
float32[] current_normalized_x
float32[] current_normalized_y

# Matches: entry m says previous keypoint match_previous[m] corresponds to current keypoint
# match_current[m]. Indices are 0-based into the keypoint arrays above; each index appears at
# most once (DAC's uniqueness constraint). Sorted by match_previous.
uint32[] match_previous
uint32[] match_current
# Euclidean distance between the two matched features' weighted attribute vectors
# (dimensionless, in the matcher's normalised attribute units; smaller is more similar).
float32[] match_distance

# Tracks, parallel to the keypoint arrays: the id of each keypoint's track. A current keypoint
# matched to previous keypoint i has current_track_ids = previous_track_ids[i]; an unmatched
# one starts a new track. Ids are unique for the life of the node (or of a dac_bag run), also
# across resets, and never 0; the track starting at keypoint j of the frame with sequence
# number s has id s * 2^24 + j + 1. previous_track_ids equal the current_track_ids of the
# message before (the same frame) unless reset_before, or at a chunk boundary of a dac_bag
# run that cut a bag into chunks: there the previous frame's keypoints are the chunk's own, a
# track that goes on keeps its id and length, and one that starts there (the chunk's own)
# has id s * 2^24 + n + j + 1, n the keypoint count of that frame in the message before.
# current_track_lengths: frames the track has been seen in, this one included (>= 1).
uint64[] previous_track_ids
uint64[] current_track_ids
uint32[] current_track_lengths

# DAC run facts. epochs: epochs run (one epoch = one half epoch in each map).
# converged: the paper's stop test held: every non-occluded feature of both frames is in a
# match confirmed by both maps. It is NOT a quality flag: with a motion prior DAC usually ends
# after its scheduled epochs without that test (stop_reason "max_epochs"), and those matches
# are as good; read stop_reason to know why DAC ended.
# stop_reason: "converged" (the test held), "max_epochs" (the scheduled epochs ran: the usual
# end with a motion prior, dac.max_epochs / prior.aligned_epochs / prior.epochs_at_floor),
# "stalled" (an epoch at the final schedules changed no state, so later epochs would not
# either; the few features left in no match are UNCONFIRMED in OcclusionMaps) or "deadline"
# (the node's time_budget cut DAC short: the matches found so far, fewer than usual).
uint32 epochs
bool converged
string stop_reason
# Wall-clock processing time of this pair (detection, attributes and matching), milliseconds.
float32 processing_time_ms
# Every motion prediction that went into the pair, "+"-joined in the order used: first what
# placed the track rescue's features ("gyro" when the IMU's rotation did; else the previous
# pair's motion, not named), then where DAC's prior came from: "aligned" (the motion of the
# previous frame's features as the track rescue's alignment found them again), "gyro" (the
# IMU's rotation, with the previous pair's other motion), "stream" (the previous pair's
# motion), "refit" (the motion the first prior's matches agreed on), "coarse" (a pass on
# downscaled frames) or "none" (a cold start, as in the paper). E.g. "gyro+aligned".
string motion_prior
