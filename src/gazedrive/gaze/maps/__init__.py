"""Synced gaze → saliency maps (eq. 1), the central-bias crops of section 2.2, and figures."""
