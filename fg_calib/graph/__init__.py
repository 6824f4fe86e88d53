"""The factor graph: keys, calibration parameters with bounded priors, observation factors, build(), and the
marginal information of the parameters (marginals.py)."""

from fg_calib.graph.build import Problem, Values, build_problem
from fg_calib.graph.params import ParamSpec, parameter_specs

__all__ = ["Problem", "ParamSpec", "Values", "build_problem", "parameter_specs"]
