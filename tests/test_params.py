"""OT-RBM parameters: defaults are the paper's, TOML round trip, clear errors."""

from __future__ import annotations

import tomllib

import pytest

from otrbm.cli.main import main
from otrbm.errors import ParameterError
from otrbm.rules.params import FiberParams, dump_toml, load_params, params_from_dict


def test_defaults_are_the_papers_values():
    p = FiberParams()
    assert (p.lv.alpha_endo, p.lv.alpha_epi, p.lv.beta_endo, p.lv.beta_epi) == (-60, 60, -20, 20)
    assert (p.rv.alpha_endo, p.rv.alpha_epi, p.rv.beta_endo, p.rv.beta_epi) == (90, -25, 0, 20)
    for ot in (p.lvot, p.rvot):
        assert (ot.alpha_endo, ot.alpha_epi, ot.beta_endo, ot.beta_epi) == (90, 0, 0, 0)
    t = p.transmural
    assert (t.phi_lv_endo, t.phi_rv_endo, t.phi_epi) == (-2, 1, 0)
    assert p.septum.mode == "continuity" and p.longitudinal.mode == "paper" and not p.trabeculae.enabled


def test_dump_is_commented_toml_that_reads_back(tmp_path):
    text = dump_toml()
    assert "Greenbaum" in text and "# " in text
    data = tomllib.loads(text)
    assert data["rv"]["alpha_endo"] == 90.0
    f = tmp_path / "p.toml"
    f.write_text(text.replace("discontinuity = 0.0", "discontinuity = 30.0")
                 .replace('mode = "continuity"', 'mode = "discontinuity"'))
    p = load_params(f)
    assert p.septum.mode == "discontinuity" and p.septum.discontinuity == 30.0
    assert p.lv == FiberParams().lv


@pytest.mark.parametrize(
    "data, match",
    [
        ({"lv": {"alpha_endoo": 1}}, "unknown parameter lv.alpha_endoo"),
        ({"lvv": {}}, r"unknown parameter section \[lvv\]"),
        ({"lv": {"alpha_endo": 200}}, "lv.alpha_endo = 200.0 is out of range"),
        ({"rv": {"beta_epi": -95}}, "rv.beta_epi = -95.0 is out of range"),
        ({"septum": {"mode": "smooth"}}, "septum.mode = 'smooth' is not allowed"),
        ({"lv": {"alpha_endo": "sixty"}}, "wrong type. Fix: give a number"),
        ({"solver": {"threads": 2.5}}, "solver.threads = 2.5 has the wrong type. Fix: give a whole number"),
        ({"septum": {"mode": 3}}, "septum.mode = 3 has the wrong type. Fix: give a quoted string"),
        ({"transmural": {"phi_lv_endo": 1.0, "phi_rv_endo": -2.0}}, "phi_lv_endo < phi_epi < phi_rv_endo"),
        ({"regions": {"ot_w_threshold": 2.0}}, r"regions.ot_w_threshold = 2.0 is out of range"),
    ],
)
def test_bad_parameters_are_named(data, match):
    with pytest.raises(ParameterError, match=match):
        params_from_dict(data)


def test_cli_params_dump_and_check(tmp_path, capsys):
    assert main(["params", "--dump"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "p.toml"
    f.write_text(text)
    assert main(["params", "--check", str(f)]) == 0
    f.write_text("[lv]\nalpha_end = 3\n")
    assert main(["params", "--check", str(f)]) == 2
    assert "unknown parameter lv.alpha_end" in capsys.readouterr().err
    assert main(["params", "--check", str(tmp_path / "missing.toml")]) == 2
