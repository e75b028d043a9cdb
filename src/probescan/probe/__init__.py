"""The touch probe: tip calibration, one model for the whole flag, tip measurement.

``pose`` fits the flag's pose to corners seen in both cameras, with its covariance;
``tip_calibration`` finds the tip per face (three scanned planes, or pivoting);
``flag_bundle`` measures the real layout of the flag's faces from free-hand views;
``measure`` turns one acquisition into a tip in the world with its covariance;
``synthetic`` makes exact synthetic observations for tests and benchmarks.
"""
