"""Inverse problems: gradients through rollouts, seed-replica ensembles and calibration."""
