"""Acquisition: everything the lab PC runs during a session, and nothing else.

Device codecs (``devices/*_codec.py``, pure) and drivers (RFT80 over CAN, Xsens Xbus trackers, MVN
UDP), the lab's devices as the daemon runs them (``lab_devices``), the 10-DOF body model (``body/``),
rotations, the host clock and the 100 Hz grid (``clock``, ``sync``), the processing chain
(``processing``), the event vocabulary (``events``), the lab configuration and calibration file
formats (``config``, ``calibration_file``), MCAP recording and reading (``recording/``), the control
socket (``control``), and the daemon with its consumer interface (``daemon``, ``consumers``).

Room rule (DESIGN.md): daq imports third-party libraries only, never learners, plugins, calibration,
hw_sim or rhhi. Other rooms reach the daemon through its consumer interface and the entry points.
"""
