"""Gaze files as trackers and analysis tools write them, read into raw gaze streams.

Each format (OGAMA, Tobii Pro Lab, EyeLink) parses its files into screen-pixel recordings;
:mod:`.screen` maps them to frame pixels and episodes the same way for all of them.
"""
