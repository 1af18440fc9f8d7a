"""uwarm_virtual: the rig's hardware minus the metal (virtual CiA 402 drives, the RS232 box), for HIL."""
