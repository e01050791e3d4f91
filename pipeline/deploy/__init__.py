"""Running a trained policy on a LeRobot robot: the same frozen encoder, at the control rate."""
