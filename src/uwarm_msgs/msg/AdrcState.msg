# ADRC internals per joint (parallel arrays, indexed like name), one per control step.
std_msgs/Header header
string[] name
float64[] td_v1     # TD tracking signal, rad
float64[] td_v2     # TD derivative, rad/s
float64[] eso_z1    # ESO position estimate, rad
float64[] eso_z2    # ESO velocity estimate, rad/s
float64[] eso_z3    # ESO total-disturbance estimate, rad/s^2
float64[] u         # NLSEF output, rad/s^2
float64[] u_comp    # U = u - z3 (virtual input after compensation), rad/s^2
float64[] tau       # joint torque after decoupling and saturation, N m
float64[] tau_applied  # torque the observer took as applied over the last period, N m: the plant's report
                       # (JointState.effort) where it gives one, else the controller's own last torque
float64[] error     # tracking error: reference position - measured position, rad
