"""The policy server the robot talks to (openpi-compatible websocket protocol)."""
