"""gazedrive.gaze"""
