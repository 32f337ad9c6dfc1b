"""Simulated hardware: a synthetic therapist-patient cohort and the devices that play it.

The cohort (``scenario`` over ``design``, ``personas``, ``kinematics``, ``therapist``; ``wrenches``,
``cohort``) has a known ground-truth torque policy; the device simulators (``rft80``,
``xbus_tracker``, ``mvn_streamer``) emit it as real CAN frames, Xbus bytes on pseudo-terminals and MVN
UDP datagrams, built with their own encoders so that a decoder bug cannot hide behind the same bug in
an encoder; ``lab`` is the whole simulated lab, found by the daemon through the ``rhhi.simulators``
entry point. Room rule: imports daq's pure modules only, never its codecs.
"""
