"""Gaze streams on the tracker clock → one gaze point per frame (section 2.1 of the paper)."""
