"""Gaze recorded while a recorded or a live drive is on screen: a Tobii Pro tracker, or the
mouse of a person driving with the keyboard."""
