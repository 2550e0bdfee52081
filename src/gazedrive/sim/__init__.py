"""gazedrive.sim"""
