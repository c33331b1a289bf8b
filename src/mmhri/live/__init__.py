"""The live radar loop: capture (DCA1000 over UDP, a file, the simulator) -> DSP -> perception -> HTR."""
