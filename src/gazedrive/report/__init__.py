"""gazedrive.report"""
