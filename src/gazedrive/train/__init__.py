"""gazedrive.train"""
