"""Learning from demonstrations: the plugin contract and everything around the learners.

The learner contract (``base``), pluggy hookspecs and the registry, the GMM/EM/BIC/GMR numerics
(``gmm/``), the dataset (``dataset``: the one road from a session file to demonstrations), alignment,
the evaluation protocol and its splits, outcome measures, statistics, reports, the conformance suite
(``testing``), and on-line prediction in the daemon (``online/``).
Room rule: imports daq's pure modules only (recording, processing, body, calibration file, rotations,
events, consumers); never calibration, hw_sim or rhhi.
"""
