"""OT-RBM parameters: dataclasses with the paper's values as defaults, and their TOML file.

Angles are in degrees, in the paper's convention (Doste et al. 2019, Sec. 2.3.1):
α rotates e_c about e_t, β then tilts the fibre about the rotated e_l. How these
map onto the physical helix angle is fixed once in :mod:`otrbm.rules.rotation`:
LV helix angle H = −α, RV (and RVOT) helix angle H = +α, so the paper's values
give H = +60° (LV endo), −60° (LV epi), 90° (RV endo, longitudinal), −25° (RV epi).

``otrbm params --dump`` writes :func:`dump_toml` output; :func:`load_params`
reads it back, rejecting unknown keys and out-of-range values.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from ..config import check_choice, check_range, read_toml, sections_from_dict, toml_value
from ..errors import ParameterError


@dataclass(frozen=True)
class AngleSet:
    """α/β at the endocardium (d = 0) and epicardium (d = 1), degrees."""

    alpha_endo: float
    alpha_epi: float
    beta_endo: float
    beta_epi: float


@dataclass(frozen=True)
class TransmuralParams:
    """Dirichlet values of Φ and the valve condition (paper Sec. 2.3)."""

    phi_lv_endo: float = -2.0
    phi_rv_endo: float = 1.0
    phi_epi: float = 0.0
    valve_condition: str = "zero-flux"


@dataclass(frozen=True)
class LongitudinalParams:
    """How ∇Ψ is built: ``paper`` (Eq. 1) or ``single`` (authors' code)."""

    mode: str = "paper"


@dataclass(frozen=True)
class InterpolationParams:
    """How α/β go from the ventricle (w = 1) to the outflow tract (w = 0)."""

    outflow_axis: str = "nearest"


@dataclass(frozen=True)
class SeptumParams:
    """Septal blend (Eq. 5): continuity, a prescribed discontinuity, or none."""

    mode: str = "continuity"
    discontinuity: float = 0.0


@dataclass(frozen=True)
class TrabeculaeParams:
    """Authors' code, optional: α pulled to 90° near the endocardium where |∇Φ| is small."""

    enabled: bool = False
    depth: float = 0.15
    gradient_ratio: float = 0.5


@dataclass(frozen=True)
class RegionParams:
    """Thresholds of the ``region`` output (LV, RV, LVOT, RVOT, septum)."""

    ot_w_threshold: float = 0.1
    septum_sigma_threshold: float = 0.5


@dataclass(frozen=True)
class SolverParams:
    """Linear solver of the Laplace problems (shared by every fibre method)."""

    method: str = "auto"
    tol: float = 1e-8
    threads: int = 2
    """independent solves at once (the OT-RBM's two ventricles and σ), never more than the cores; the fields
    are the same bit for bit. Measured on this 2-core machine (memory-bound kernels share its bandwidth):
    1.2x faster at 0.94 M nodes (62.6 vs 75.2 s) for +14 % peak memory (3.0 vs 2.65 GB); at 81 k within
    the run-to-run noise (3.96 vs 4.94 s interleaved in one process, 4.27 vs 3.62 s in separate runs).
    1 for the least memory."""

    def __post_init__(self) -> None:
        check_choice("solver.method", self.method, ("auto", "amg", "direct", "cg"))
        check_range("solver.tol", self.tol, 0.0, 1.0, closed=False)
        if not isinstance(self.threads, int) or isinstance(self.threads, bool):
            raise ParameterError(f"solver.threads = {self.threads!r} must be a whole number. Fix: use 1 or 2")
        check_range("solver.threads", self.threads, 1, 2)


@dataclass(frozen=True)
class FiberParams:
    """All OT-RBM settings. ``FiberParams()`` is the paper's method."""

    lv: AngleSet = AngleSet(-60.0, 60.0, -20.0, 20.0)
    rv: AngleSet = AngleSet(90.0, -25.0, 0.0, 20.0)
    lvot: AngleSet = AngleSet(90.0, 0.0, 0.0, 0.0)
    rvot: AngleSet = AngleSet(90.0, 0.0, 0.0, 0.0)
    transmural: TransmuralParams = field(default_factory=TransmuralParams)
    longitudinal: LongitudinalParams = field(default_factory=LongitudinalParams)
    interpolation: InterpolationParams = field(default_factory=InterpolationParams)
    septum: SeptumParams = field(default_factory=SeptumParams)
    trabeculae: TrabeculaeParams = field(default_factory=TrabeculaeParams)
    regions: RegionParams = field(default_factory=RegionParams)
    solver: SolverParams = field(default_factory=SolverParams)

    def __post_init__(self) -> None:
        validate_params(self)


_CHOICES = {
    ("transmural", "valve_condition"): ("zero-flux", "endocardial"),
    ("longitudinal", "mode"): ("paper", "single"),
    ("interpolation", "outflow_axis"): ("nearest", "as-written"),
    ("septum", "mode"): ("continuity", "discontinuity", "none"),
}

#: comment per TOML entry (what it is and where it comes from)
COMMENTS: dict[str, str] = {
    "lv": "Left ventricle at w = 1 (apico-basal region); paper Sec. 2.3.1, after Greenbaum 1981",
    "rv": "Right ventricle at w = 1; paper Sec. 2.3.1 (Greenbaum 1981, Ho 2006, Sanchez-Quintana 2015). "
    "alpha_endo = 90 is longitudinal",
    "lvot": "LV outflow tract, the values at w = 0; paper Sec. 2.3.1 (Sanchez-Quintana 2015): endo longitudinal, "
    "epi circumferential. Note: the LV interpolates alpha_endo from -60 (w=1) to +90 (w=0) as the paper "
    "writes; -90 is the same axis reached by the shorter path",
    "rvot": "RV outflow tract, the values at w = 0; paper Sec. 2.3.1",
    "alpha_endo": "degrees; rotation of e_c about e_t at the endocardium (d = 0)",
    "alpha_epi": "degrees; rotation of e_c about e_t at the epicardium (d = 1)",
    "beta_endo": "degrees; transverse tilt about the rotated e_l at the endocardium",
    "beta_epi": "degrees; transverse tilt about the rotated e_l at the epicardium",
    "transmural": "Transmural field Phi (paper Sec. 2.3): Dirichlet values; the sign of Phi assigns LV (< 0) / "
    "RV (> 0)",
    "phi_lv_endo": "paper: -2 (LV owns 2/3 of the septum)",
    "phi_rv_endo": "paper: +1",
    "phi_epi": "paper: 0",
    "valve_condition": "'zero-flux' (default: valve rims have no condition in Phi) or 'endocardial' (authors' "
    "code: MV/AV take the LV endo value, TV/PV the RV endo value)",
    "longitudinal": "Longitudinal direction (paper Eq. 1)",
    "interpolation": "How alpha/beta go from the ventricle (w = 1) to the outflow tract (w = 0)",
    "outflow_axis": "'nearest' (default): a fibre is an axis, so the outflow-tract angle is taken as the "
    "equivalent axis (alpha +- 180, beta negated) nearest the ventricle's value: the LV endocardium turns "
    "from H = +60 to longitudinal through H = +75, not through circumferential. 'as-written': interpolate "
    "the numbers as given (LV alpha_endo -60 -> +90 passes through 0, circumferential, at w = 0.6)",
    "mode": "",
    "septum": "Septal interpolation alpha_final = alpha (1 - sigma) + alpha_septal sigma (paper Eq. 4)",
    "discontinuity": "degrees added on the RV side at the septal interface when mode = 'discontinuity'",
    "trabeculae": "Authors' code, optional: near-endocardial nodes with small |grad Phi| get alpha pulled to 90",
    "enabled": "off by default (not in the paper)",
    "depth": "transmural depth d below which the rule may act (0..1)",
    "gradient_ratio": "acts where |grad Phi| < gradient_ratio x the median |grad Phi| of the ventricle",
    "regions": "Region labels in the output (LV, RV, LVOT, RVOT, septum)",
    "ot_w_threshold": "outflow tract where w < this (0..1)",
    "septum_sigma_threshold": "septum where sigma >= this (0..1), outside the outflow tracts",
    "solver": "Linear solver for the Laplace problems",
    "method": "'auto' (direct below 6000 unknowns, else AMG-CG), 'amg', 'direct' or 'cg'",
    "tol": "relative residual of iterative solves",
}
_MODE_COMMENTS = {
    "longitudinal": "'paper': grad Psi = w grad Psi_basal + (1 - w) grad Psi_OT (Eq. 1); 'single': one field per "
    "ventricle, apex = 0, both valves = 1 (authors' public code)",
    "septum": "'continuity' (default): LV and RV fibres meet without a jump at the septal interface; "
    "'discontinuity': plus the angle below; 'none': no septal interpolation",
}


def validate_params(p: FiberParams) -> None:
    """Raise :class:`ParameterError` naming the first invalid value."""
    for vent in ("lv", "rv", "lvot", "rvot"):
        a = getattr(p, vent)
        for name in ("alpha_endo", "alpha_epi"):
            check_range(f"{vent}.{name}", getattr(a, name), -180.0, 180.0, "degrees")
        for name in ("beta_endo", "beta_epi"):
            check_range(f"{vent}.{name}", getattr(a, name), -90.0, 90.0, "degrees")
    for (section, key), choices in _CHOICES.items():
        check_choice(f"{section}.{key}", getattr(getattr(p, section), key), choices)
    t = p.transmural
    if not (t.phi_lv_endo < t.phi_epi < t.phi_rv_endo):
        raise ParameterError(
            f"transmural values must satisfy phi_lv_endo < phi_epi < phi_rv_endo (got {t.phi_lv_endo}, "
            f"{t.phi_epi}, {t.phi_rv_endo}). Fix: the paper uses -2, 0, +1"
        )
    check_range("septum.discontinuity", p.septum.discontinuity, -180.0, 180.0, "degrees")
    for section, key in (("regions", "ot_w_threshold"), ("regions", "septum_sigma_threshold"),
                         ("trabeculae", "depth"), ("trabeculae", "gradient_ratio")):
        check_range(f"{section}.{key}", getattr(getattr(p, section), key), 0.0, 1.0)


def params_from_dict(data: dict[str, Any], base: FiberParams | None = None) -> FiberParams:
    """Build parameters from a nested dict (TOML layout); unknown keys raise :class:`ParameterError`."""
    return sections_from_dict(data, base or FiberParams(), "see `otrbm params --dump`")


def load_params(path: str | Path | None) -> FiberParams:
    """Read a TOML parameter file (``None`` → the paper's defaults)."""
    if path is None:
        return FiberParams()
    return params_from_dict(read_toml(path, "OT-RBM parameter file", "`otrbm params --dump`"))


def dump_toml(p: FiberParams | None = None) -> str:
    """The parameters as a commented TOML document (defaults: the paper's values)."""
    p = p or FiberParams()
    lines = [
        "# otrbm OT-RBM parameters (Doste et al. 2019). Angles in degrees, paper's convention:",
        "# LV helix angle H = -alpha, RV helix angle H = +alpha (H from the circumferential direction,",
        "# positive towards the base, transmural axis pointing out of the cavity).",
        "# alpha/beta vary linearly in transmural depth d (0 endo, 1 epi) and in w (1 apico-basal, 0 outflow tract).",
        "",
    ]
    for f in fields(p):
        section = getattr(p, f.name)
        if not is_dataclass(section):
            continue
        lines.append(f"# {COMMENTS.get(f.name, '')}".rstrip())
        lines.append(f"[{f.name}]")
        for sf in fields(section):
            comment = _MODE_COMMENTS.get(f.name) if sf.name == "mode" else COMMENTS.get(sf.name, "")
            value = toml_value(getattr(section, sf.name))
            lines.append(f"{sf.name} = {value}" + (f"  # {comment}" if comment else ""))
        lines.append("")
    return "\n".join(lines)
