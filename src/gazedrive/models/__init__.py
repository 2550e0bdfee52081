"""gazedrive.models"""
