"""uwarm_core: the pure common core every uwarm package may import, and which imports nothing of
ours and no ROS: config loading and checked getters (config), parameters declared once (params),
the arm model and its kernel (model, kernel), the engagement contract of every plant (engagement),
and loop statistics (loop_stats)."""
