"""The runtime: what every way of running a robot (serve, live, trials, demo) shares.

- `config`: one `RuntimeConfig` (checkpoint, tracker incl. the safety distance, proximity check)
  from a TOML file plus CLI overrides, printed at start;
- `session`: one robot's loop state, radar -> DSP -> perception -> HTR -> policy, on one clock;
- `live_loop`: frames from a live source through a session at the radar's rate, newest first.
"""
