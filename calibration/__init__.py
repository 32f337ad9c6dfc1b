"""Calibration procedures: stationary bias capture, cuff gravity identification, sensor set-up.

They run the lab's devices through daq's drivers (or the simulated lab), guide the operator, and
write daq's calibration file format (``daq.calibration_file``), which the daemon reads.
Room rule: imports daq only.
"""
