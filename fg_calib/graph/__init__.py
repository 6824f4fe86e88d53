"""The factor graph: keys, calibration parameters with bounded priors, observation factors, build()."""

from fg_calib.graph.build import Problem, build_problem
from fg_calib.graph.params import ParamSpec, parameter_specs

__all__ = ["Problem", "ParamSpec", "build_problem", "parameter_specs"]
