"""uwarm_host: the host above the driver and the controllers, as ros2_control's controller manager
sits above hardware and controllers. ``driver_node`` (its executable) is uwarm_driver's driver_node
with the control loop composed into the driver's cycle (``composed``), for the hil_composed and
rig_composed profiles; uwarm_driver itself imports no controller code."""
