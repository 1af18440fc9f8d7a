# The plug-in's gains (tests/plugin_pkg/uwarm_pd_gravity.py), in adrc_node's section as every
# controller's file: the node hosting the controllers reads them with the others.
adrc_node:
  ros__parameters:
    pd_gravity:
      kp: [60.0, 10.0]  # N m/rad
      kd: [8.0, 1.5]    # N m s/rad
