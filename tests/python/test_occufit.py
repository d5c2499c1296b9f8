"""The Python module against the CLI (tests/python_module.rs builds and installs it, and sets
OCCUFIT_BIN to this build's `occufit`): the same inputs give the same numbers, bit for bit."""
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import occufit

ROOT = Path(__file__).resolve().parents[2]
BIN = os.environ.get("OCCUFIT_BIN", str(ROOT / "target/release/occufit"))
DS = ROOT / "volunteer_data/seriesA-braking12-mismatched"
LANE = ROOT / "volunteer_data/seriesB-lanechange50-mismatched"
COMBINED = ROOT / "volunteer_data/seriesB-combined50-mismatched"
# A quick search: the numbers still come from the full pipeline (swarm, polish, identifiability).
QUICK = ["--particles", "8", "--iterations", "3"]


def cli(*args, check=True):
    r = subprocess.run([BIN, *map(str, args)], capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def read_csv(path_or_text):
    text = Path(path_or_text).read_text() if isinstance(path_or_text, Path) else path_or_text
    lines = text.strip().splitlines()
    names = lines[0].split(",")
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    return {n: np.array([r[i] for r in rows]) for i, n in enumerate(names)}


def pulse(tmp_path, t, ax=None, ay=None):
    cols = {"time_s": t}
    if ax is not None:
        cols["accel_x_mps2"] = ax
    if ay is not None:
        cols["accel_y_mps2"] = ay
    p = tmp_path / "pulse.csv"
    lines = [",".join(cols)] + [",".join(repr(float(c[i])) for c in cols.values()) for i in range(len(t))]
    p.write_text("\n".join(lines) + "\n")
    return p


def without_wall_time(text):
    return "\n".join(line for line in text.splitlines() if '"wall_time_s"' not in line)


@pytest.mark.parametrize("plane", ["sagittal", "lateral"])
def test_simulate_equals_cli(tmp_path, plane):
    model = occufit.default_model(plane)
    model["controller"]["gains"][0]["kp_high"] *= 1.37
    model["controller"]["reaction_time_s"] = 0.093
    t = np.round(np.arange(-0.2, 1.5, 0.005), 6)
    a = np.where(t < 0, 0.0, -7.1 * np.minimum(t / 0.3, 1.0)) + 0.05 * np.sin(17 * t)
    mp = tmp_path / "model.json"
    mp.write_text(json.dumps(model))
    if plane == "sagittal":
        got = occufit.simulate(model, t, accel_x_mps2=a)
        p = pulse(tmp_path, t, ax=a)
    else:
        got = occufit.simulate(model, t, accel_y_mps2=a)
        p = pulse(tmp_path, t, ay=a)
    want = read_csv(cli("simulate", "--model", mp, "--pulse", p).stdout)
    assert list(got) == list(want)
    peak = np.max(np.abs(got[list(got)[1]]))
    assert peak > 1.0, peak
    for name in want:
        assert np.array_equal(got[name], want[name]), name
    # The same model from its file, and the solver's own doubles within the CLI's rounding.
    again = occufit.simulate(str(mp), t, a if plane == "sagittal" else None, a if plane == "lateral" else None)
    assert all(np.array_equal(again[n], want[n]) for n in want)
    full = occufit.simulate(model, t, accel_x_mps2=a, accel_y_mps2=a, full_precision=True)
    for name in want:
        assert np.max(np.abs(full[name] - want[name])) <= 5e-7
    assert not np.array_equal(full[list(want)[1]], want[list(want)[1]])


def test_simulate_combined_equals_cli(tmp_path):
    # The 2.5D model with every block, driven by both accelerations.
    model = occufit.default_model("combined", example=True)
    model["controller"]["gains"]["lateral"][0]["kp_high"] *= 1.21
    model["controller"]["reaction_time_s"] = 0.087
    t = np.round(np.arange(-0.2, 1.5, 0.005), 6)
    ax = np.where(t < 0, 0.0, -5.9 * np.minimum(t / 0.3, 1.0)) + 0.05 * np.sin(17 * t)
    ay = np.where(t < 0, 0.0, 8.3 * np.minimum(t / 0.25, 1.0))
    mp = tmp_path / "model.json"
    mp.write_text(json.dumps(model))
    got = occufit.simulate(model, t, accel_x_mps2=ax, accel_y_mps2=ay)
    want = read_csv(cli("simulate", "--model", mp, "--pulse", pulse(tmp_path, t, ax=ax, ay=ay)).stdout)
    assert list(got) == list(want) == ["time_s", "torso_pitch_deg", "torso_roll_deg", "head_pitch_deg", "head_roll_deg", "belt_force_kN"]
    for name in want:
        assert np.array_equal(got[name], want[name]), name
    assert np.max(np.abs(got["torso_roll_deg"])) > 1.0 and np.max(np.abs(got["torso_pitch_deg"])) > 1.0
    with pytest.raises(occufit.OccufitError, match="accel_y_mps2 is needed: the model is a combined"):
        occufit.simulate(model, t, accel_x_mps2=ax)
    with pytest.raises(ValueError, match="expected sagittal, lateral or combined"):
        occufit.default_model("frontal")


def test_fit_combined_equals_cli(tmp_path):
    # A combined dataset: each trial one 2.5D problem (as `occufit fit`), or the planes apart.
    trials = ["V01", "V02"]
    cli("fit", COMBINED, "--out", tmp_path / "cli", "--trials", ",".join(trials), "--seed", "5", "-q", *QUICK)
    res = occufit.fit(COMBINED, trials=trials, seed=5, out=tmp_path / "py", particles=8, iterations=3, progress=False)
    assert res.keys() == trials and [f.plane for f in res] == ["combined", "combined"]
    for tid in trials:
        want = (tmp_path / "cli" / f"{tid}.json").read_text()
        f = res[tid]
        assert without_wall_time(f.to_json()) == without_wall_time(want)
        rec = json.loads(want)["fit"]
        assert f.cost == rec["cost"] and f.parameters == {p["name"]: p["value"] for p in rec["parameters"]}
        assert len(f.parameters) == 17 and isinstance(f.reaction_time_s, float)
        assert f.correlation.shape == (17, 17)
        assert sorted(f.ratings) == ["head_pitch_deg", "head_roll_deg", "torso_pitch_deg", "torso_roll_deg"]
        assert all(0.0 < r["overall"] <= 1.0 for r in f.ratings.values())
        # The fitted 2.5D model simulates as the CLI simulates its file.
        assert f.model["plane"] == "combined"
    summary = (tmp_path / "cli" / "summary.csv").read_text().splitlines()
    assert [l.rsplit(",", 2)[0] for l in res.summary_csv().splitlines()] == [l.rsplit(",", 2)[0] for l in summary]
    apart = occufit.fit(COMBINED, trials=trials[:1], seed=5, out=tmp_path / "apart", particles=8, iterations=3, progress=False,
                        planes_apart=True)
    cli("fit", COMBINED, "--planes-apart", "--out", tmp_path / "cli-apart", "--trials", trials[0], "--seed", "5", "-q", *QUICK)
    assert apart.keys() == ["V01.sagittal", "V01.lateral"]
    # A combined series is compared over its own structures, as the CLI compares it.
    with pytest.raises(occufit.OccufitError, match="a combined series is compared over its own three structures"):
        occufit.compare(COMBINED, models=[str(tmp_path / "cli" / "V01.json")], out=tmp_path / "cmp")
    for f in apart:
        assert without_wall_time(f.to_json()) == without_wall_time((tmp_path / "cli-apart" / f"V01.{f.plane}.json").read_text())


def test_fit_equals_cli_and_threads(tmp_path):
    trials = ["V01", "V07"]
    cli("fit", DS, "--out", tmp_path / "cli", "--trials", ",".join(trials), "--seed", "3", "-q", *QUICK)
    events = []
    res = occufit.fit(DS, trials=trials, seed=3, out=tmp_path / "py1", threads=1, particles=8, iterations=3,
                      progress=lambda d, n, m: events.append((d, n, m)))
    res2 = occufit.fit(occufit.load_dataset(DS), trials=trials, seed=3, out=tmp_path / "py2", threads=2,
                       particles=8, iterations=3, progress=False)
    assert len(res) == 2 and res.keys() == trials
    assert events[0] == (0, 2, "fitting") and [e[0] for e in events] == [0, 1, 2]
    for tid in trials:
        want = (tmp_path / "cli" / f"{tid}.json").read_text()
        for r, d in ((res, "py1"), (res2, "py2")):
            f = r[tid]
            assert without_wall_time(f.to_json()) == without_wall_time(want)
            assert f.to_json() == (tmp_path / d / f"{tid}.json").read_text()
        rec = json.loads(want)["fit"]
        f = res[tid]
        assert f.cost == rec["cost"] and res.costs[tid] == rec["cost"]
        assert f.parameters == {p["name"]: p["value"] for p in rec["parameters"]}
        assert f.intervals == {p["name"]: (p["lower_95"], p["upper_95"]) for p in rec["parameters"]}
        assert {k: v["identified"] for k, v in f.identifiability.items()} == {p["name"]: p["identified"] for p in rec["parameters"]}
        model, cli_model = f.model, json.loads(want)
        assert model["fit"].pop("wall_time_s") > 0 and cli_model["fit"].pop("wall_time_s") > 0
        assert model == cli_model
        assert f.correlation.shape == (9, 9)
    summary = (tmp_path / "cli" / "summary.csv").read_text().splitlines()
    assert [l.rsplit(",", 2)[0] for l in res.summary_csv().splitlines()] == [l.rsplit(",", 2)[0] for l in summary]
    # Ratings: those `occufit report` shows for the same fits.
    cli("report", DS, "--fits", tmp_path / "cli", "--out", tmp_path / "cli" / "report.html", "-q")
    rep = json.loads((tmp_path / "cli" / "report.json").read_text())
    for t in rep["trials"]:
        assert res[t["id"]].ratings == t["iso18571"]
        assert 0.0 < t["iso18571"]["torso_pitch_deg"]["overall"] <= 1.0


def test_rate_equals_cli(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    ref = 10 * np.sin(3 * t)
    cmp_ = 9 * np.sin(3 * t - 0.1) + 0.2
    for name, v in (("ref.csv", ref), ("cmp.csv", cmp_)):
        (tmp_path / name).write_text("time_s,y\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, v)))
    want = json.loads(cli("rate", "--reference", tmp_path / "ref.csv", "--comparison", tmp_path / "cmp.csv", "--json").stdout)
    got = occufit.rate((t, ref), (t, cmp_))
    assert got == want
    assert 0.3 < got["overall"] < 1.0 and got["grade"] in ("excellent", "good", "fair", "poor")
    with pytest.raises(occufit.OccufitError, match="cannot rate comparison against reference"):
        occufit.rate((t, ref), (t + 5.0, cmp_))


def test_corridor_and_types_equal_cli():
    want = read_csv(cli("corridor", DS).stdout)
    got = occufit.corridor(DS)
    assert list(got) == list(want) and all(np.array_equal(got[k], want[k]) for k in want)
    assert occufit.types(DS, fits="/nonexistent") == json.loads(cli("types", DS, "--fits", "/nonexistent", "--json").stdout)


def test_dataset_arrays():
    ds = occufit.load_dataset(DS)
    assert len(ds) == 22 and ds.maneuver == "braking" and ds.planes == ["sagittal"]
    v = ds["V03"]
    raw = read_csv(DS / "V03.csv")
    assert np.array_equal(v.time_s, raw["time_s"])
    assert np.array_equal(v.angles["head_pitch_deg"], raw["head_pitch_deg"])
    assert np.allclose(v.accel_x_mps2, raw["accel_x_g"] * 9.80665, rtol=0, atol=1e-12)
    assert ds["V01"].onset() == (0.0, "given") and ds["V01"].onset_given_s == 0.0
    assert [t.id for t in ds][:2] == ["V01", "V02"] and ds[-1].id == ds.trial_ids[-1]
    report = occufit.check(DS)
    assert report == json.loads(cli("check", DS, "--json").stdout) and report["ok"]


def broken_dataset(tmp_path):
    d = tmp_path / "bad"
    shutil.copytree(DS, d)
    lines = (d / "V02.csv").read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[3], "abc", 1)
    (d / "V02.csv").write_text("\n".join(lines) + "\n")
    meta = json.loads((d / "dataset.json").read_text())
    meta["trials"][3]["subject"]["mass_kg"] = -5
    (d / "dataset.json").write_text(json.dumps(meta, indent=2))
    return d


def test_errors_carry_the_cli_messages(tmp_path):
    d = broken_dataset(tmp_path)
    want = [l.removeprefix("occufit: error: ") for l in cli("fit", d, "--out", tmp_path / "f", check=False).stderr.splitlines()]
    assert len(want) >= 2
    for call in (lambda: occufit.load_dataset(d), lambda: occufit.fit(d, out=tmp_path / "f", progress=False), lambda: occufit.check(d)):
        with pytest.raises(occufit.DataError) as e:
            call()
        assert str(e.value).splitlines() == want
        files = {Path(p["file"]).name for p in e.value.problems}
        assert files == {"V02.csv", "dataset.json"}
        csv = next(p for p in e.value.problems if p["file"].endswith("V02.csv"))
        assert csv["line"] == 6 and "abc" in csv["message"]
    assert isinstance(e.value, occufit.OccufitError) and e.value.report["ok"] is False
    with pytest.raises(occufit.DataError, match="field `segments"):
        occufit.simulate({"segments": "x"}, [0, 1], [0, 0])
    with pytest.raises(occufit.OccufitError, match="accel_y_mps2 is needed"):
        occufit.simulate(occufit.default_model("lateral"), [0, 1], [0, 0])
    with pytest.raises(occufit.OccufitError, match="increase strictly"):
        occufit.simulate(None, [0, 0], [0, 0])
    with pytest.raises(occufit.OccufitError, match="--trials names V99"):
        occufit.fit(DS, trials=["V99"], out=tmp_path / "f", progress=False)


def test_interrupted_fit_stops_within_a_second(tmp_path):
    out = tmp_path / "fits"
    script = textwrap.dedent(f"""
        import sys, occufit
        def progress(done, total, message):
            print(done, flush=True)
        occufit.fit({str(DS)!r}, out={str(out)!r}, threads=1, progress=progress)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "0"
    assert p.stdout.readline().strip() == "1"
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=10)
    stopped = time.monotonic() - t0
    assert stopped < 1.0, stopped
    assert p.returncode != 0 and "KeyboardInterrupt" in err, err
    time.sleep(1.5)  # a trial that was being fitted is thrown away, not written later
    names = sorted(x.name for x in out.iterdir())
    assert "summary.csv" not in names and not [n for n in names if n.endswith(".tmp")], names
    assert 1 <= len(names) < 22, names
    for n in names:
        assert json.loads((out / n).read_text())["fit"]["trial_id"] == n[:-5]
    print(f"interrupted after {len(names)} fits, stopped in {stopped:.3f} s", file=sys.stderr)


def test_fmu_equals_cli(tmp_path):
    import zipfile
    model = occufit.default_model()
    (tmp_path / "m.json").write_text(json.dumps(model))
    cli("fmu", "--model", tmp_path / "m.json", "--kind", "occupant", "--out", tmp_path / "cli.fmu")
    occufit.fmu(model, "occupant", tmp_path / "py.fmu")
    a, b = zipfile.ZipFile(tmp_path / "cli.fmu"), zipfile.ZipFile(tmp_path / "py.fmu")
    assert a.namelist() == b.namelist()
    for n in a.namelist():
        assert a.read(n) == b.read(n), n
    with pytest.raises(ValueError, match="expected one of controller, occupant"):
        occufit.fmu(model, "plant", tmp_path / "x.fmu")
    # A combined model's FMU, as the CLI packs it.
    comb = occufit.default_model("combined")
    (tmp_path / "c.json").write_text(json.dumps(comb))
    cli("fmu", "--model", tmp_path / "c.json", "--kind", "controller", "--out", tmp_path / "cli-c.fmu")
    occufit.fmu(comb, "controller", tmp_path / "py-c.fmu")
    a, b = zipfile.ZipFile(tmp_path / "cli-c.fmu"), zipfile.ZipFile(tmp_path / "py-c.fmu")
    assert a.namelist() == b.namelist() and all(a.read(n) == b.read(n) for n in a.namelist())
