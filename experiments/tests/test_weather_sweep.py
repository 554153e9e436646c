"""The weather sweep: its conditions, sigma_u / V by hand, and the files one run writes."""

import json
import os
import subprocess
import sys

import pytest

from experiments import weather_sweep


def test_sigma_u_over_v_by_hand():
    # Light, W20 = 15 kt = 7.72 m/s: sigma_w = 0.772 m/s, sigma_u = sigma_w / (0.177 + 0.000823 x 10)^0.4
    # = 0.772 / 0.5095 = 1.515 m/s at 10 ft, over the 10 m/s approach: 0.15.
    assert weather_sweep.sigma_u_over_airspeed(15) == pytest.approx(0.1515, abs=5e-4)
    assert weather_sweep.sigma_u_over_airspeed(30) == pytest.approx(2 * weather_sweep.sigma_u_over_airspeed(15))
    assert weather_sweep.sigma_u_over_airspeed(0) == 0.0


def test_conditions_cover_each_sweep_and_share_the_common_ones():
    conditions = list(weather_sweep.conditions(["direction", "crosswind", "turbulence"]))
    assert [c[0] for c in conditions[:8]] == ["direction"] * 8   # in the order asked
    assert len(conditions) == 8 + 11 + 6
    assert len({weather for _, _, weather in conditions}) == 8 + 11 + 6 - 3   # 90/270 deg = +-3 m/s; calm twice
    winds = {level: weather.wind for kind, level, weather in conditions if kind == "direction"}
    assert winds[90] == (0.0, 3.0, 0.0) and winds[180] == (-3.0, 0.0, 0.0)
    assert winds[45] == pytest.approx((2.1213, 2.1213, 0.0), abs=1e-4)
    with pytest.raises(ValueError, match="direction"):
        list(weather_sweep.conditions(["gale"]))


def _run(tmp_path, *args):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run([sys.executable, "-m", "experiments.weather_sweep", *args], capture_output=True,
                          text=True, timeout=300, env=env)


def test_one_sweep_writes_its_table_json_and_plot(tmp_path):
    out = tmp_path / "sweep"
    result = _run(tmp_path, "--policy", "autopilot", "--episodes", "1", "--seed", "100", "--sweeps", "direction",
                  "--out", str(out))
    assert result.returncode == 0, result.stderr
    rows = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    assert [r["level"] for r in rows] == list(weather_sweep.DIRECTIONS_DEG)
    assert all(r["episodes"] == 1 and r["landed"] in (0, 1) for r in rows)
    table = (tmp_path / "sweep.md").read_text()
    assert "| 90 | (0.00, 3.00) |" in table
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.json", "sweep.md", "sweep.png"]

    # Continued from its own JSON, the same sweep flies nothing and writes the same rows and table.
    again = _run(tmp_path, "--policy", "autopilot", "--episodes", "1", "--seed", "100", "--sweeps", "direction",
                 "--reuse", str(tmp_path / "sweep.json"), "--out", str(tmp_path / "again"))
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("(reused)") == len(weather_sweep.DIRECTIONS_DEG)
    assert json.loads((tmp_path / "again.json").read_text())["rows"] == rows
    assert (tmp_path / "again.md").read_text() == table


class _Flights:
    """Stands in for evaluate_policy: records what it was asked to fly."""

    def __init__(self):
        self.flown = []

    def __call__(self, task, policy, episodes, seed, weather):
        self.flown.append((policy, episodes, weather))
        return dict(summary=dict(success_rate=0.5, missed={}, lateral_error=0.1, sink_rate=0.2,
                                 heading_error_deg=1.0))


def test_reused_rows_are_not_flown_again_and_other_episodes_are(monkeypatch):
    flights = _Flights()
    monkeypatch.setattr(weather_sweep, "evaluate_policy", flights)
    first = weather_sweep.sweep("land_random", ["autopilot"], 2, 2, 100, ["turbulence"])
    assert len(flights.flown) == len(weather_sweep.W20_KT)

    # The crosswind sweep shares calm air with the turbulence rows: it is taken from them, so 10 flights.
    flights.flown.clear()
    rows = weather_sweep.sweep("land_random", ["autopilot"], 2, 2, 100, ["turbulence", "crosswind"], earlier=first)
    assert rows[:len(first)] == first
    assert [weather.wind[1] for _, _, weather in flights.flown] == [v for v in weather_sweep.CROSSWIND if v]
    calm = [r for r in rows if r["level"] == 0]
    assert len(calm) == 2 and calm[0]["landed"] == calm[1]["landed"] == 1

    # Another episode count, or another policy, is a sweep of its own: flown.
    flights.flown.clear()
    weather_sweep.sweep("land_random", ["autopilot", "zero"], 3, 3, 100, ["turbulence"], earlier=first)
    assert len(flights.flown) == 2 * len(weather_sweep.W20_KT)


def test_a_bad_sweep_or_out_directory_is_refused_before_flying(tmp_path):
    result = _run(tmp_path, "--sweeps", "gale", "--out", str(tmp_path / "sweep"))
    assert result.returncode == 2 and "--sweeps" in result.stderr
    result = _run(tmp_path, "--out", str(tmp_path / "missing" / "sweep"))
    assert result.returncode == 2 and "does not exist" in result.stderr
    assert list(tmp_path.iterdir()) == []
    other_seed = tmp_path / "seed1.json"
    other_seed.write_text(json.dumps(dict(task="land_random", seed=1, rows=[])))
    result = _run(tmp_path, "--reuse", str(other_seed), "--out", str(tmp_path / "sweep"))
    assert result.returncode == 2 and "seed1.json: flew task 'land_random' with seed 1" in result.stderr
    result = _run(tmp_path, "--reuse", str(tmp_path / "none.json"), "--out", str(tmp_path / "sweep"))
    assert result.returncode == 2 and "none.json: no such weather sweep JSON file" in result.stderr
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(dict(task="land_random", seed=100, rows=[dict(policy="autopilot", level=0)])))
    result = _run(tmp_path, "--reuse", str(broken), "--out", str(tmp_path / "sweep"))
    assert result.returncode == 2 and "broken.json: row 0 is not a sweep row (it lacks sweep, episodes" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.json", "seed1.json"]
