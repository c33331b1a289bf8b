"""The robot: dual-arm kinematics, the simulated delivery task, closed-loop trials."""
