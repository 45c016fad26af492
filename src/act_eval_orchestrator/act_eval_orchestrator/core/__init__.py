"""Pure-Python core: imports no rclpy and no message types."""
