"""mmHRI: a robot that serves a person it is not allowed to see.

Data flows one way (see DESIGN.md): radar -> dsp -> perception -> reasoning -> policy.
"""

__version__ = "0.1.0"
