"""``rfpt run plants-gallery``: the uncontrolled plants of Figs. 3.1-3.9 through the CLI."""

from __future__ import annotations

import json

import numpy as np

from rfpt_jax import cli
from rfpt_jax.experiments import plants_gallery as gallery


def test_gallery_writes_three_figures(tmp_path, capsys):
    out = tmp_path / "gallery"
    assert cli.main(["run", "plants-gallery", "--out", str(out), "--horizon", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["figures"] == ["fhn.png", "chua.png", "duffing.png"]
    assert summary["controllers"] == {} and summary["claims"] == []
    for name in summary["figures"]:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "controller" not in capsys.readouterr().out.splitlines()[1]  # no empty table


def test_free_run_applies_no_control():
    # one 1 ms cycle from the initial state moves along the uncontrolled field of (3.6)-(3.7)
    from rfpt_jax.plants import duffing

    plant = duffing.Duffing()
    x0 = [duffing.INITIAL_STATE[k] for k in plant.state_names]
    t, x, p = gallery.free_run(plant, duffing.TRUE_PARAMS, x0, 1e-3, 0.002)
    assert t.shape == (2,) and np.allclose(x[0], x0)
    f0 = np.asarray(plant.vector_field(0.0, np.asarray(x0), np.zeros(1), p))
    np.testing.assert_allclose((x[1] - x[0]) / 1e-3, f0, rtol=2e-2)
