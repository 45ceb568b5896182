"""The 1 kHz runtime: the compiled step, the UDP protocol and bridge, the control loop,
and a loopback robot to run it against."""
