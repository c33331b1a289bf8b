"""Signal processing: ADC cube -> range-Doppler maps, RDT windows and point clouds."""
