"""Simulated hardware: a synthetic therapist-patient cohort and the RFT80 / Xsens devices."""
