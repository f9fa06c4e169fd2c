"""Robot pose streams with covariance from wheel odometry."""
