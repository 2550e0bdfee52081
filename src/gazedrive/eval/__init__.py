"""gazedrive.eval"""
