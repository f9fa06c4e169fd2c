"""ROS 2 without a bridge: our messages on rmw_zenoh's keys (``rfcompass run ros2``)."""
