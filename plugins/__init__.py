"""The built-in learner plugins (`tpgmm`, `lut`), written exactly as a third party would."""
