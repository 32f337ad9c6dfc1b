"""Calibration: stationary bias capture, cuff gravity identification, sensor checks, the file."""
