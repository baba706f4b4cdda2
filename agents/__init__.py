"""The robot side: controllers (pure) and the robot process."""
