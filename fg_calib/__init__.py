"""fg_calib: kinematic calibration from perceptual redundancy on a GTSAM factor graph."""

__version__ = "0.1.0"
