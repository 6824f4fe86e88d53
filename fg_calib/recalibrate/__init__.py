"""``fgcalib recalibrate``: start from an earlier result and correct only what changed (the thesis's Exp. 4;
docs/model.md, "Recalibration").

Three modes, all on the bags of CONFIG (the *new* data) and an earlier ``calibration.yaml`` (the
*parent*, which must be for the same robot and the same parameter set):

* **hold** (default, ``--free J1,J2``): every parameter keeps its earlier estimate, baked into the
  robot model (``KinematicTree.with_offsets``); only the named joints' configured parameters are
  estimated, as corrections on top of the earlier estimate (prior N(0, σ_prior) and the bound
  barriers apply to the *change*). Totals: origin Δ_total = Δ_old · Δ_new (conjugated by the earlier
  angle offset when the joint has one, so that origin · Δ_total · motion(q + δ_total) is exact),
  angle δ_total = δ_old + δ_new. The result reports totals; held parameters are marked
  ``held: true`` with the earlier estimate and the *earlier sigma* (they are as uncertain as they
  were: reporting 0 would claim they are exact). The covariance of the freed parameters propagates
  the held ones' earlier covariance to first order (Σ_f = Σ_f|h + K Σ_h Kᵀ, K = H_ff⁻¹ H_fh from the
  new data with landmarks marginalised), so their sigma does not pretend the held parameters are
  exact; ``sigma_given_held`` gives the conditional sigma. Cross-covariances are −K Σ_h.
* **keep_covariance** (``--keep-covariance``): nothing is held; the earlier posterior (estimates and
  full covariance over every free axis) becomes one joint Gaussian prior over all parameters
  (graph/priors.py), replacing the per-parameter priors (the barriers stay, on the totals). Joints
  named with ``--free`` drop out of it and get their configured prior around the earlier estimate
  instead (use it for a link that may have moved). Class radii keep their configured priors. The
  earlier covariance enters without its variance-factor inflation (the new result applies the new
  variance factor, so the inflation is not compounded).
* **check** (``--check``): a change detector. With the earlier parameters fixed, only the landmarks
  are solved on the new data, and the whitened residuals are tested: χ² with
  dof = 3·observations − 3·landmarks (− estimated class radii), divided by the parent's variance
  factor when that exceeds 1 (the same honesty scaling as its error bars). p ≥ α: "consistent".
  Otherwise each configured joint (or each ``--free`` joint) is freed alone as in hold mode and
  the χ² drop is reported; the joint with the largest drop is the link that most likely moved,
  with whether freeing it alone makes the data consistent.

In every mode, the "before" statistics in the result are the *earlier calibration applied to the
new data*; association uses the earlier calibration as its model.

Modules: :mod:`~fg_calib.recalibrate.session` (the earlier result, ``--free``, :func:`compose`, the new
data and what every mode shares: :func:`held_prep`, :func:`specs_of`), :mod:`~fg_calib.recalibrate.held`
(hold mode), :mod:`~fg_calib.recalibrate.keep_covariance` (keep-covariance mode),
:mod:`~fg_calib.recalibrate.detector` (check mode: the change detector, its ``check.yaml`` and table),
:mod:`~fg_calib.recalibrate.output` (option checks and writing the result).
"""

from fg_calib.recalibrate.detector import (
    DEFAULT_ALPHA,
    CheckResult,
    LinkTest,
    NullDistribution,
    check,
    print_check,
    write_check,
)
from fg_calib.recalibrate.held import recalibrate_held
from fg_calib.recalibrate.keep_covariance import recalibrate_keep_covariance
from fg_calib.recalibrate.output import check_options, check_out_dir, write
from fg_calib.recalibrate.session import (
    Parent,
    RecalibrationError,
    Session,
    compose,
    held_prep,
    load_parent,
    open_session,
    resolve_free,
    specs_of,
)

__all__ = [
    "DEFAULT_ALPHA",
    "CheckResult",
    "LinkTest",
    "NullDistribution",
    "Parent",
    "RecalibrationError",
    "Session",
    "check",
    "check_options",
    "check_out_dir",
    "compose",
    "held_prep",
    "load_parent",
    "open_session",
    "print_check",
    "recalibrate_held",
    "recalibrate_keep_covariance",
    "resolve_free",
    "specs_of",
    "write",
    "write_check",
]
