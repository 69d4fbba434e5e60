"""The live loop behind `streamest monitor`: a MAVLink link in, the causal EKF, and the sinks
(live MCAP recording, terminal view, web page, Foxglove server), with link statistics and alarms."""
