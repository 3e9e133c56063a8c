"""ETH/UCY data: the parser and 10 Hz resampling, data paths, 8 s windows, the cache, synthetic data and the deviation model."""
