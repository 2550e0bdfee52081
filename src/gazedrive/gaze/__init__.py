"""Eye gaze: sources and tracker files → raw streams, sync to frames, saliency maps."""
