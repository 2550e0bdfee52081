"""The synthetic driver-gaze model: where a driver would look, from the recorded car pose and
track, written as the stream a tracker would record (or drawn live, one frame at a time)."""
