"""The radar simulator: produces what an IWR1843 + DCA1000 would, nothing more."""
