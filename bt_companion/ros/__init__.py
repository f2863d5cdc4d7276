"""ROS 2 (rclpy) backend; rclpy is imported only inside, never by the core."""
