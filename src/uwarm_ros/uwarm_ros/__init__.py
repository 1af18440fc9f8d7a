"""uwarm_ros: the ROS runtime helpers of uwarm's nodes (rclpy init, middleware environment, QoS,
run_node, the declared parameters' descriptors, the control thread, /diagnostics and real-time
options, the engagement's services). Imported by nodes and graph tools only; pure code imports
uwarm_core instead."""
