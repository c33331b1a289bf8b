"""The runtime: what every way of running a robot (serve, live, trials, demo) shares."""
