"""cdpr-sim simulate and reproduce write what they promise."""
import csv
import json
import math
import subprocess
import sys

import numpy as np

import cdpr_env
import numpy_reference as ref
from cdpr_env.cli import main
from cdpr_env.simulation import CSV_COLUMNS


def test_simulate_writes_csv_and_json(tmp_path, capsys):
    csv_path, json_path = tmp_path / "run.csv", tmp_path / "run.json"
    rc = main(["simulate", "--case", "B", "--controller", "composite", "--duration", "6",
               "--csv", str(csv_path), "--json", str(json_path)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    data = json.loads(json_path.read_text())
    assert data == printed
    for key in ("diverged", "t_end", "rms_error_after_5s", "max_abs_error_after_5s",
                "min_tension", "max_tension", "final_rho", "wall_s"):
        assert key in data
    assert data["diverged"] is False and len(data["rms_error_after_5s"]) == 3
    rows = list(csv.reader(csv_path.read_text().splitlines()))
    assert rows[0] == CSV_COLUMNS
    assert len(rows) == 6001 + 1
    assert float(rows[1][0]) == 0.0
    # The JSON's minimum tension is the minimum of the CSV's tension columns.
    t = np.array([[float(v) for v in r[7:11]] for r in rows[1:]])
    assert math.isclose(t.min(), data["min_tension"], rel_tol=1e-12)


def test_csv_drum_angles_give_its_tensions_through_the_numpy_plant(tmp_path):
    # The q columns are the drum angles: with the pose columns they give the
    # tension columns through the independent NumPy plant (Case B's K).
    path = tmp_path / "b.csv"
    assert main(["simulate", "--case", "B", "--duration", "0.5", "--csv", str(path)]) == 0
    rows = list(csv.reader(path.read_text().splitlines()))
    head = rows[0]
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    col = {n: data[:, head.index(n)] for n in head}
    plant = ref.paper_setup(cdpr_env.CASES["B"][1])[0]
    for i in range(0, len(data), 50):
        s = np.zeros(14)
        s[0:3] = [col["x"][i], col["y"][i], col["phi"][i]]
        s[6:10] = [col[f"q{j}"][i] for j in range(1, 5)]
        t = [col[f"t{j}"][i] for j in range(1, 5)]
        np.testing.assert_allclose(plant.tension(s), t, rtol=1e-9, atol=1e-9)
    assert np.ptp(col["q1"]) > 0


def test_non_adaptive_run_has_empty_rho_columns(tmp_path):
    path = tmp_path / "pid.csv"
    assert main(["simulate", "--controller", "composite_pid", "--duration", "0.05",
                 "--csv", str(path)]) == 0
    rows = list(csv.reader(path.read_text().splitlines()))
    assert rows[1][11:14] == ["", "", ""]


def test_diverged_run_reports_nulls(tmp_path, capsys):
    rc = main(["simulate", "--case", "A", "--controller", "adaptive_robust", "--duration", "10"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert m["diverged"] is True and m["t_end"] < 10
    assert m["rms_error_after_5s"] is None


def test_reproduce_case_a(tmp_path):
    p = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "reproduce", "--case", "A",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) == {"A/composite", "A/adaptive_robust", "A/composite_pid", "A/composite_ctc"}
    assert metrics["A/adaptive_robust"]["diverged"] is True
    for name in ("fig03_A_adaptive_robust_pose.png", "fig05_A_composite_pose.png",
                 "fig07_A_composite_rho.png", "fig08_A_composite_tensions.png",
                 "A_composite.csv", "summary.md"):
        f = tmp_path / name
        assert f.exists() and f.stat().st_size > 0, name
    assert (tmp_path / "fig07_A_composite_rho.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (tmp_path / "summary.md").read_text()
    assert "| A/composite |" in summary and "claims" in summary
    # No temporary files left behind.
    assert not list(tmp_path.glob(".*.tmp"))


def test_bench_smoke_runs_and_prints_a_table():
    # Only that it runs and reports; nothing here asserts a time.
    p = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "bench", "--quick", "--only", "env"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "| workload |" in p.stdout and "single env step" in p.stdout


def test_version_and_trajectory_options(capsys):
    import pytest

    import cdpr_env

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"cdpr-sim {cdpr_env.__version__}"
    assert main(["simulate", "--trajectory", "circle", "--param", "radius=0.1", "--param",
                 "period=5", "--duration", "6"]) == 0
    m = json.loads(capsys.readouterr().out)
    ref = cdpr_env.simulate("A", duration=6, trajectory="circle",
                            trajectory_params={"radius": 0.1, "period": 5}).metrics()
    assert m["rms_error_after_5s"] == ref["rms_error_after_5s"]
    assert main(["simulate", "--trajectory", "circle", "--param", "radus=0.1", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory.radus" in err


def test_spatial_robot_on_the_command_line(tmp_path, capsys):
    csv_path = tmp_path / "s.csv"
    assert main(["simulate", "--robot", "ipanema2", "--duration", "6", "--csv", str(csv_path)]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["diverged"] is False and len(m["rms_position_error_after_5s"]) == 3
    rows = list(csv.reader(csv_path.read_text().splitlines()))
    assert rows[0][:8] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"] and "qz_d" in rows[0]
    assert [c for c in rows[0] if c.startswith("q") and c[1:].isdigit()] == [f"q{i}" for i in range(1, 9)]
    assert len(rows) == 6000 + 1 and rows[0][-1] == "feasible"
    assert all(r[-1] == "1.0" for r in rows[1:])
    tension = np.array([[float(r[rows[0].index(f"t{i}")]) for i in range(1, 9)] for r in rows[1:]])
    assert math.isclose(tension.min(), m["min_tension"], rel_tol=1e-12)


def test_simulate_open_loop_controller_on_the_command_line(tmp_path, capsys):
    hold = cdpr_env.holding_torques("kntu_planar")
    sched = tmp_path / "torques.csv"
    rows = [hold * (1.0 + 0.01 * k) for k in range(30)]
    sched.write_text("u1,u2,u3,u4\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows))
    out, js = tmp_path / "o.csv", tmp_path / "o.json"
    assert main(["simulate", "--controller", "open_loop", "--torques", str(sched),
                 "--csv", str(out), "--json", str(js)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(js.read_text())
    assert printed["robot"] == "kntu_planar" and printed["periods"] == 30
    lines = list(csv.reader(out.read_text().splitlines()))
    head, data = lines[0], np.array([[float(v) if v else np.nan for v in r] for r in lines[1:]])
    u = data[:, [head.index(f"u{i}") for i in range(1, 5)]]
    np.testing.assert_array_equal(u[:-1], np.array(rows))
    assert np.isnan(u[-1]).all()
    # A closed-loop argument is refused and nothing is written.
    bad = tmp_path / "bad.csv"
    assert main(["simulate", "--controller", "open_loop", "--set", "plant.m=3",
                 "--csv", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'set'" in err and not bad.exists()
    assert main(["simulate", "--torques", str(sched), "--csv", str(bad)]) == 2
    assert "'torques'" in capsys.readouterr().err and not bad.exists()


def test_open_loop_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["open-loop", "--robot", "ipanema2", "--duration", "0.1", "--csv", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["periods"] == 100 and r["diverged"] is None and abs(r["final_pose"]["z"] - 3.5) < 1e-9
    hold = r["holding_torques"]
    sched = tmp_path / "torques.csv"
    sched.write_text("u1,u2,u3,u4,u5,u6,u7,u8\n" + "\n".join(",".join(map(repr, hold)) for _ in range(50)))
    assert main(["open-loop", "--robot", "ipanema2", "--torques", str(sched)]) == 0
    assert json.loads(capsys.readouterr().out)["periods"] == 50
    sched.write_text("1,2,3\n")
    bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "open-loop", "--robot", "ipanema2",
                          "--torques", str(sched), "--csv", str(tmp_path / "never.csv")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "torques" in bad.stderr
    assert not (tmp_path / "never.csv").exists()
    for argv, word in [(["simulate", "--robot", str(tmp_path / "none.toml")], "robot"),
                       (["simulate", "--robot", "ipanema2", "--case", "A"], "case")]:
        bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", *argv], capture_output=True, text=True)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and word in bad.stderr, bad.stderr


def test_spatial_reproduction_writes_its_outputs(tmp_path):
    out = tmp_path / "ipanema2"
    assert main(["reproduce", "--robot", "ipanema2", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"S_composite.csv", "S_adaptive_robust.csv", "metrics.json", "summary.md",
            "figS1_pose_composite.png", "figS2_tensions_composite.png", "figS3_sweep.png"} <= names
    m = json.loads((out / "metrics.json").read_text())
    sweep = [k for k in m if k.startswith("sweep/composite/")]
    assert len(sweep) == 5 and all(not m[k]["diverged"] for k in sweep)
    assert "Does the fast term decide stability?" in (out / "summary.md").read_text()
    # The planar reproduction refuses other robots instead of ignoring them.
    bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "reproduce", "--robot", "ipanema2",
                          "--set", "plant.m=3", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_params_lists_every_parameter_with_its_default(capsys):
    from cdpr_env import _core, parameter_names

    assert main(["params"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| name")]
    assert [r.split(" | ")[0][2:] for r in rows] == parameter_names()
    assert "| ctrl.Kv | 600 | N m s/m |" in out
    assert main(["params", "ctc.*"]) == 0
    assert capsys.readouterr().out.count("| ctc.") == 2
    defaults = {name: d for name, d, *_ in _core.parameter_table()}
    assert defaults["plant.m"] == [3.0] and defaults["model.m"] == [2.5]


def test_unwritable_outputs_fail_before_any_work(tmp_path):
    import time

    for argv in (["simulate", "--duration", "3000", "--csv", "/proc/nope/run.csv"],
                 ["open-loop", "--robot", "ipanema2", "--csv", "/proc/nope/o.csv"],
                 ["workspace", "--robot", "kntu_planar", "--grid=-1:1:0.1,-1:1:0.1",
                  "--csv", "/proc/nope/w.csv"]):
        t0 = time.perf_counter()
        bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", *argv], capture_output=True, text=True)
        assert bad.returncode != 0 and bad.stderr.count("\n") == 1, bad.stderr
        assert time.perf_counter() - t0 < 10.0  # a 3000 s run with a CSV would take far longer


def test_a_reader_that_goes_away_ends_the_command_quietly():
    # `cdpr-sim params | head -1`: the pipe closes before the output is
    # written; the command stops as a Unix tool does on SIGPIPE, without a
    # traceback or an error line.
    with subprocess.Popen([sys.executable, "-m", "cdpr_env.cli", "params"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        p.stdout.close()
        err = p.stderr.read().decode()
        rc = p.wait(timeout=60)
    assert rc == 141 and err == "", err


def test_a_refused_run_leaves_nothing_behind(tmp_path, capsys):
    hang = tmp_path / "hang.toml"
    src = (cdpr_env.ROBOTS_DIR / "kntu_planar.toml").read_text()
    hang.write_text(src.replace("anchors = [[-1.1, -1.1], [1.1, -1.1], [1.1, 1.1], [-1.1, 1.1]]",
                                "anchors = [[-1.1, 1.1], [1.1, 1.1], [0.5, 1.1], [-0.5, 1.1]]"))
    (tmp_path / "afile").write_text("")
    for argv, word in [
        (["--robot", str(hang), "--out", str(tmp_path / "a")], "wrench closure"),
        (["--set", "plant.m=-1", "--out", str(tmp_path / "b" / "c")], "plant.m"),
        (["--robot", "ipanema2", "--set", "plant.m=3", "--out", str(tmp_path / "d")], "--set"),
        (["--case", "A", "--out", str(tmp_path / "afile" / "e")], "not a folder"),
    ]:
        assert main(["reproduce", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and word in err, err
    # Nor does a refused simulation with its outputs in a new folder.
    assert main(["simulate", "--robot", str(hang), "--csv", str(tmp_path / "f" / "o.csv")]) == 2
    assert "wrench closure" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "hang.toml"]


def test_outputs_go_into_new_folders_and_are_checked_where_they_resolve(tmp_path, capsys):
    # A new folder is created by the writer, figures included.
    png, csv_path = tmp_path / "new" / "map.png", tmp_path / "other" / "w.csv"
    assert main(["workspace", "--robot", "kntu_planar", "--kind", "closure", "--grid=-0.5:0.5:0.5,-0.5:0.5:0.5",
                 "--png", str(png), "--csv", str(csv_path)]) == 0
    assert png.stat().st_size > 0 and csv_path.stat().st_size > 0
    # A link is checked where it points: into a file's "folder", refused by name.
    (tmp_path / "afile").write_text("")
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "afile" / "o.csv")
    assert main(["simulate", "--duration", "0.01", "--csv", str(link)]) == 2
    err = capsys.readouterr().err
    assert "parameter 'csv'" in err and "not a folder" in err
    # An --out that exists but is no folder (a dangling link) is refused before the runs.
    dangling = tmp_path / "gone"
    dangling.symlink_to(tmp_path / "nowhere")
    assert main(["reproduce", "--case", "A", "--out", str(dangling)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_params_of_a_robot_file_give_its_values(capsys):
    assert main(["params", "--robot", "ipanema2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {c[1].strip(): c[2].strip() for c in (ln.split("|") for ln in lines[3:])}
    assert list(rows) == cdpr_env.robot.spatial_parameter_names()
    d = cdpr_env.robot_description("ipanema2")
    # The values are the description's (the true and nominal sections).
    nums = lambda text: [float(v) for v in text.split(",")]  # noqa: E731
    assert nums(rows["plant.m"]) == [d["true"]["mass"]]
    assert nums(rows["model.m"]) == [d["nominal"]["mass"]]
    np.testing.assert_array_equal(nums(rows["plant.anchors"]), np.asarray(d["true"]["anchors"]).ravel())
    assert rows["plant.EA"] == "-" and nums(rows["ctrl.t_min"]) == [d["t_min"]]
    # A planar file, its gains only.
    assert main(["params", "--robot", "tests/robots/planar_six.toml", "ctrl.*"]) == 0
    out = capsys.readouterr().out
    assert "planar, 6 cables" in out and "| ctrl.Lambda | 10 |" in out and "plant." not in out
    assert main(["params", "--robot", "nope"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
