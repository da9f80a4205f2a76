"""Paired row comparison (`vf_lightning.evaluation.paired`, `benchmarks/compare_rows.py`)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from config_worker import run_python

from vf_lightning.evaluation import paired

REPO = Path(__file__).resolve().parents[1]


def _result(i: int, success: bool, start: float, final: float) -> dict:
    return {"task_index": i, "success": success, "initial_distance": start, "final_distance": final, "trace": [{"distance": start}]}


def _write_row(folder: Path, results: list[dict]) -> None:
    folder.mkdir(parents=True)
    for r in results:
        (folder / f"{r['task_index']:04d}.json").write_text(json.dumps(r))


def test_sign_test_matches_the_binomial_by_hand():
    assert paired.sign_test_p(5, 0) == pytest.approx(2 / 32)
    assert paired.sign_test_p(0, 5) == pytest.approx(2 / 32)
    assert paired.sign_test_p(3, 1) == pytest.approx(2 * (1 + 4) / 16)
    assert paired.sign_test_p(7, 2) == pytest.approx(2 * (1 + 9 + 36) / 512)
    assert paired.sign_test_p(0, 0) == 1.0
    with pytest.raises(ValueError, match="-1"):
        paired.sign_test_p(-1, 2)


def test_compare_rows_counts_discordant_pairs_on_common_tasks_only():
    a = {
        0: _result(0, True, 0.10, 0.02),
        1: _result(1, False, 0.10, 0.30),   # wrong way
        2: _result(2, False, 0.10, 0.10),   # untouched
        3: _result(3, True, 0.10, 0.01),
        9: _result(9, True, 0.10, 0.00),    # not in b: left out
    }
    b = {
        0: _result(0, True, 0.10, 0.03),
        1: _result(1, True, 0.10, 0.04),
        2: _result(2, True, 0.10, 0.02),
        3: _result(3, False, 0.10, 0.08),   # short
        5: _result(5, False, 0.10, 0.10),   # not in a
    }
    s = paired.compare_rows(a, b)
    assert s["tasks"] == [0, 1, 2, 3] and s["num_tasks"] == 4
    assert (s["a_successes"], s["b_successes"]) == (2, 3)
    assert s["a_only"] == [3] and s["b_only"] == [1, 2]
    assert s["success_difference"] == pytest.approx(0.25)
    # per-task differences 0, +1, +1, -1: mean 0.25, sample variance (3 - 4 * 0.0625) / 3
    assert s["success_difference_se"] == pytest.approx(math.sqrt((3 - 0.25) / 3 / 4))
    assert s["sign_test_p"] == pytest.approx(1.0)
    gains = [-0.01, 0.26, 0.08, -0.07]
    assert s["improvement_difference"] == pytest.approx(sum(gains) / 4)
    assert s["transitions"] == {"success->success": 1, "wrong_way->success": 1, "untouched->success": 1, "success->short": 1}


def test_compare_rows_refuses_rows_without_common_tasks():
    with pytest.raises(ValueError, match="share no finished task"):
        paired.compare_rows({0: _result(0, True, 0.1, 0.0)}, {1: _result(1, True, 0.1, 0.0)})


def test_load_row_names_the_missing_folder_and_a_broken_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="'nope'"):
        paired.load_row(tmp_path, "nope")
    folder = tmp_path / "tasks" / "registration"
    _write_row(folder, [_result(0, True, 0.1, 0.0)])
    (folder / "0001.json").write_text('{"task_index": 1}')
    with pytest.raises(ValueError, match="0001.json.*'success'"):
        paired.load_row(tmp_path, "registration")


def test_compare_rows_cli_on_two_output_folders(tmp_path):
    _write_row(tmp_path / "base" / "tasks" / "registration", [_result(i, i == 0, 0.1, 0.02 if i == 0 else 0.1) for i in range(3)])
    _write_row(tmp_path / "tie" / "tasks" / "registration", [_result(i, i < 2, 0.1, 0.02 if i < 2 else 0.1) for i in range(2)])
    out = tmp_path / "cmp.json"
    cmd = [
        sys.executable, "benchmarks/compare_rows.py", "--a", f"{tmp_path / 'base'}:registration",
        "--b", f"{tmp_path / 'tie'}:registration", "--output", str(out),
    ]
    proc = run_python(cmd, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(out.read_text())
    assert stats["tasks"] == [0, 1] and stats["b_only"] == [1] and stats["a_only"] == []
    assert "| successes | 1 (50 %) | 2 (100 %) |" in proc.stdout
    assert "untouched->success 1" in proc.stdout
    named = run_python([*cmd, "--labels", "plain,tie"], cwd=REPO, timeout=120)
    assert named.returncode == 0 and "| paired, 2 tasks | plain | tie |" in named.stdout
    one = run_python([*cmd, "--labels", "plain"], cwd=REPO, timeout=120)
    assert one.returncode == 2 and "'plain'" in one.stderr
    bad = run_python([*cmd[:3], "registration", *cmd[4:]], cwd=REPO, timeout=120)
    assert bad.returncode == 2 and "OUTPUT_DIR:ROW" in bad.stderr and "'registration'" in bad.stderr
    assert "Traceback" not in bad.stderr
    # a reader that closes the pipe at once (| head -0) cannot cost the file: it is written first
    out.unlink()
    reader = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    reader.stdout.close()  # nobody reads the table: the unbuffered print fails at once
    reader.wait(timeout=120)
    assert json.loads(out.read_text())["tasks"] == [0, 1]


def _row(solved: set[int], n: int) -> dict[int, dict]:
    return {i: _result(i, i in solved, 0.1, 0.02 if i in solved else 0.1) for i in range(n)}


def test_compare_streams_takes_the_task_as_the_unit_and_keeps_each_stream():
    # stream 0: b solves 1 and 2, a solves 0; stream 1: a and b both solve 0, b solves 2 as well.
    pairs = [(_row({0}, 4), _row({1, 2}, 4)), (_row({0}, 5), _row({0, 2}, 4))]  # task 4: a only in stream 1
    stats = paired.compare_streams(pairs)
    assert stats["tasks"] == [0, 1, 2, 3] and stats["num_streams"] == 2 and stats["num_episodes"] == 8
    assert stats["a_successes"] == 2 and stats["b_successes"] == 4
    # per task, mean over streams of b - a: task 0 (-1 + 0)/2, task 1 (1 + 0)/2, task 2 1, task 3 0
    per_task = [-0.5, 0.5, 1.0, 0.0]
    mean = sum(per_task) / 4
    se = math.sqrt(sum((x - mean) ** 2 for x in per_task) / 3) / 2
    assert stats["success_difference"] == pytest.approx(mean) and stats["success_difference_se"] == pytest.approx(se)
    assert (stats["tasks_b_ahead"], stats["tasks_a_ahead"]) == (2, 1)
    assert stats["sign_test_p"] == pytest.approx(paired.sign_test_p(2, 1))
    assert [s["b_only"] for s in stats["streams"]] == [[1, 2], [2]] and stats["streams"][0]["a_only"] == [0]
    table = paired.markdown_streams(stats, "gt", "reg")
    assert "| stream 1 | 1 | 2 | +25.0 ± 25.0 |" in table
    assert "| all 2 streams (8 episodes) | 2 (25.0 %) | 4 (50.0 %) | **+25.0 ± 32.3** |" in table
    named = paired.markdown_streams(stats, "gt", "reg", ["retrain", "seed1"])
    assert "| seed1 | 1 | 2 | +25.0 ± 25.0 |" in named and "| stream 1 |" not in named
    assert "| all 2 pairs (8 episodes) |" in named and "mean difference over pairs" in named
    with pytest.raises(ValueError, match=r"one name per \(a, b\) pair: got 1 \(\['seed1'\]\) for 2 pairs"):
        paired.markdown_streams(stats, "gt", "reg", ["seed1"])
    with pytest.raises(ValueError, match="at least one"):
        paired.compare_streams([])
    with pytest.raises(ValueError, match=r"common to every row of every stream.*\(2, 2\), \(1, 1\)"):
        paired.compare_streams([(_row({0}, 2), _row({0}, 2)), ({5: _result(5, True, 0.1, 0.0)}, {5: _result(5, True, 0.1, 0.0)})])


def test_compare_rows_cli_pairs_repeated_sides_stream_by_stream(tmp_path):
    for name, solved in (("a0", {0}), ("a1", {0}), ("b0", {1, 2}), ("b1", {0, 2})):
        _write_row(tmp_path / name / "tasks" / "row", list(_row(solved, 4).values()))
    out = tmp_path / "streams.json"
    cmd = [sys.executable, "benchmarks/compare_rows.py", "--a", f"{tmp_path / 'a0'}:row", "--a", f"{tmp_path / 'a1'}:row",
           "--b", f"{tmp_path / 'b0'}:row", "--b", f"{tmp_path / 'b1'}:row", "--labels", "gt,reg", "--output", str(out)]
    proc = run_python(cmd, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| stream 0 | 1 | 2 | +25.0 ± 47.9 |" in proc.stdout and "all 2 streams (8 episodes)" in proc.stdout
    stats = json.loads(out.read_text())
    assert stats["a"] == [f"{tmp_path / 'a0'}:row", f"{tmp_path / 'a1'}:row"] and stats["success_difference"] == pytest.approx(0.25)
    uneven = run_python(cmd[:-6] + ["--labels", "gt,reg"], cwd=REPO, timeout=120)
    assert uneven.returncode == 2 and "got 2 --a" in uneven.stderr and "1 --b" in uneven.stderr
    named = run_python(cmd + ["--pair_labels", "retrain,seed1"], cwd=REPO, timeout=120)
    assert named.returncode == 0, named.stderr
    assert "| retrain | 1 | 2 | +25.0 ± 47.9 |" in named.stdout and "| seed1 | 1 | 2 | +25.0 ± 25.0 |" in named.stdout
    assert "| stream 0 |" not in named.stdout
    assert json.loads(out.read_text())["pair_labels"] == ["retrain", "seed1"]
    bad = run_python(cmd + ["--pair_labels", "seed1"], cwd=REPO, timeout=120)
    assert bad.returncode == 2 and "--pair_labels needs one name per --a/--b pair: got 1 ('seed1') for 2 pairs" in bad.stderr


def test_compare_many_counts_per_task_solves_and_the_others_mean_on_common_tasks():
    rows = {
        "lucky": {i: _result(i, i < 3, 0.1, 0.02) for i in range(4)},
        "b": {i: _result(i, i == 0, 0.1, 0.02) for i in range(5)},  # task 4 is not common
        "c": {i: _result(i, i in (0, 3), 0.1, 0.02) for i in range(4)},
    }
    stats = paired.compare_many(rows)
    assert stats["tasks"] == [0, 1, 2, 3] and stats["successes"] == {"lucky": 3, "b": 1, "c": 2}
    assert stats["others_mean"] == {"lucky": 1.5, "b": 2.5, "c": 2.0}
    assert stats["solved_by"] == [3, 1, 1, 1] and stats["solved_by_histogram"] == [0, 3, 0, 1]
    assert stats["mean_successes"] == pytest.approx(2.0) and stats["mean_successes_se"] == pytest.approx(1 / math.sqrt(3))
    assert stats["predicted_motion"] == {"lucky": None, "b": None, "c": None}  # no max_pixel_motion in the traces
    with pytest.raises(ValueError, match="at least 2 variants"):
        paired.compare_many({"one": rows["b"]})
    with pytest.raises(ValueError, match="share no finished task"):
        paired.compare_many({"a": {0: _result(0, True, 0.1, 0.0)}, "b": {1: _result(1, True, 0.1, 0.0)}})


def test_predicted_motion_counts_still_replans_over_every_trace_step():
    results = [
        {"trace": [{"max_pixel_motion": 0.2}, {"max_pixel_motion": 3.0}]},
        {"trace": [{"max_pixel_motion": 0.99}, {"max_pixel_motion": 1.0}, {"distance": 0.1}]},  # an entry without motion
        {"success": True},  # no trace: the simulator's rows
    ]
    motion = paired.predicted_motion(results)
    assert motion["replans"] == 4 and motion["still_share"] == pytest.approx(0.5)
    assert motion["max_motion_mean"] == pytest.approx((0.2 + 3.0 + 0.99 + 1.0) / 4)
    assert paired.predicted_motion(results, still_px=5.0)["still_share"] == 1.0
    assert paired.predicted_motion([{"trace": []}, {}]) is None
    with pytest.raises(ValueError, match="still_px must be a finite number > 0, got 0"):
        paired.predicted_motion(results, still_px=0)


def test_compare_variants_cli(tmp_path):
    for name, solved in (("x", {0, 1}), ("y", {1}), ("z", set())):
        results = [_result(i, i in solved, 0.1, 0.02 if i in solved else 0.1) for i in range(3)]
        if name == "y":  # a learned row's trace: tasks 0-1 have one still replan of their two
            for r in results:
                r["trace"] = [{"distance": 0.1, "max_pixel_motion": 0.5}, {"distance": 0.1, "max_pixel_motion": 4.5}]
        _write_row(tmp_path / name / "tasks" / "gt", results)
    out = tmp_path / "variants.json"
    cmd = [sys.executable, "benchmarks/compare_variants.py", *[a for n in "xyz" for a in ("--row", f"{n}={tmp_path / n}:gt")], "--tasks", "0:2", "--output", str(out)]
    proc = run_python(cmd, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| x | 2 (100 %) | 0.5 | – | – |" in proc.stdout and "Variants solving each task: 12" in proc.stdout
    assert "| y | 1 (50 %) | 1.0 | 50 % | 2.5 |" in proc.stdout
    stats = json.loads(out.read_text())
    assert stats["tasks"] == [0, 1] and stats["successes"] == {"x": 2, "y": 1, "z": 0}
    assert stats["predicted_motion"]["y"] == {"replans": 4, "still_share": 0.5, "max_motion_mean": 2.5}
    twice = run_python([*cmd[:4], *cmd[2:4]], cwd=REPO, timeout=120)
    assert twice.returncode == 2 and "given twice" in twice.stderr
    bad = run_python([*cmd[:2], "--row", f"{tmp_path / 'x'}:gt", "--row", "y=nowhere:gt"], cwd=REPO, timeout=120)
    assert bad.returncode == 2 and "LABEL=OUTPUT_DIR:ROW" in bad.stderr and "Traceback" not in bad.stderr


def test_archive_rows_cli_keeps_rows_whole_and_pairs_like_the_folders(tmp_path):
    for name, solved in (("gt", {0, 2}), ("reg", {2, 3})):
        results = list(_row(solved, 4).values())
        for r in results:
            r["actions"] = [[0.01 * r["task_index"], -0.02]] * 3  # what replays read back
        _write_row(tmp_path / "bench" / "tasks" / name, results)
    archive = tmp_path / "rows.json"
    cmd = [sys.executable, "benchmarks/archive_rows.py", "--row", f"gt_seed2={tmp_path / 'bench'}:gt",
           "--row", f"reg_seed2={tmp_path / 'bench'}:reg", "--command", "evaluate ...", "--output", str(archive)]
    proc = run_python(cmd, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "gt_seed2: 4 tasks, 2 solved" in proc.stdout
    data = json.loads(archive.read_text())
    assert data["command"] == "evaluate ..." and data["sources"]["reg_seed2"] == f"{tmp_path / 'bench'}:reg"
    assert paired.load_spec(f"{archive}:reg_seed2", "--b") == paired.load_row(tmp_path / "bench", "reg")
    assert paired.load_spec(f"{archive}:gt_seed2")[3]["actions"] == [[0.03, -0.02]] * 3

    def compare(a: str, b: str) -> dict:
        out = tmp_path / "cmp.json"
        run = run_python([sys.executable, "benchmarks/compare_rows.py", "--a", a, "--b", b, "--output", str(out)],
                             cwd=REPO, timeout=120)
        assert run.returncode == 0, run.stderr
        return {k: v for k, v in json.loads(out.read_text()).items() if k not in ("a", "b")}

    from_folders = compare(f"{tmp_path / 'bench'}:gt", f"{tmp_path / 'bench'}:reg")
    assert from_folders == compare(f"{archive}:gt_seed2", f"{archive}:reg_seed2")
    assert from_folders["a_only"] == [0] and from_folders["b_only"] == [3]

    before = archive.read_bytes()
    again = run_python(cmd, cwd=REPO, timeout=120)
    assert again.returncode == 2 and "exists" in again.stderr and "--overwrite" in again.stderr
    assert archive.read_bytes() == before  # nothing already written is lost
    replaced = run_python([*cmd[:4], "--output", str(archive), "--overwrite"], cwd=REPO, timeout=120)
    assert replaced.returncode == 0, replaced.stderr
    assert list(json.loads(archive.read_text())["tasks"]) == ["gt_seed2"]
    twice = run_python([*cmd[:4], "--row", f"gt_seed2={tmp_path / 'bench'}:reg", "--output", str(tmp_path / "x.json")],
                           cwd=REPO, timeout=120)
    assert twice.returncode == 2 and "'gt_seed2' is given twice" in twice.stderr and not (tmp_path / "x.json").exists()
    suffix = run_python([*cmd[:4], "--output", str(tmp_path / "rows.txt")], cwd=REPO, timeout=120)
    assert suffix.returncode == 2 and "rows.txt" in suffix.stderr and ".json" in suffix.stderr


def test_load_archive_names_the_bad_file_label_and_entry(tmp_path):
    with pytest.raises(FileNotFoundError, match="no row archive"):
        paired.load_spec(f"{tmp_path / 'none.json'}:gt")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="bad.json is not a row archive .invalid JSON"):
        paired.load_archive(bad, "gt")
    bad.write_text(json.dumps({"rows": {}}))
    with pytest.raises(ValueError, match="no 'tasks' mapping"):
        paired.load_archive(bad, "gt")
    bad.write_text(json.dumps({"tasks": {"gt": [_result(0, True, 0.1, 0.0), {"task_index": 1, "success": False}]}}))
    with pytest.raises(ValueError, match=r"has no row 'reg'; it has \['gt'\]"):
        paired.load_archive(bad, "reg")
    with pytest.raises(ValueError, match=r"tasks\['gt'\]\[1\] is not a task result: it has no 'initial_distance'"):
        paired.load_archive(bad, "gt")
    with pytest.raises(ValueError, match="at least one"):
        paired.archive_rows({})


def test_rows_of_different_tasks_are_not_paired():
    """A task index names the same task only within one suite: results whose seed or family
    differ at a common index (another suite seed, another family order) are refused."""
    def task(i: int, seed: int, family: str = "push") -> dict:
        return {**_result(i, True, 0.1, 0.0), "seed": seed, "family": family}

    a = {i: task(i, 1000 + i) for i in range(3)}
    other_seed = {i: task(i, 2000 + i) for i in range(3)}
    with pytest.raises(ValueError, match=r"task 0 is another task in row 'b' than in row 'a': 'a' has seed 1000, 'b' has seed 2000"):
        paired.compare_rows(a, other_seed)
    other_family = {**a, 2: task(2, 1002, "lift")}
    with pytest.raises(ValueError, match=r"task 2 is another task in row 'b' than in row 'a': 'a' has family 'push', 'b' has family 'lift'"):
        paired.compare_rows(a, other_family)
    with pytest.raises(ValueError, match=r"task 0 is another task in row 'b of pair 1' than in row 'a of pair 0'.*seed 1000.*seed 2000"):
        paired.compare_streams([(a, a), (a, other_seed)])
    with pytest.raises(ValueError, match=r"task 2 is another task in row 'z' than in row 'x'.*family 'push'.*family 'lift'"):
        paired.compare_many({"x": a, "y": a, "z": other_family})
    # the same tasks pair; so do results that do not record a field (old hand-written archives)
    assert paired.compare_rows(a, {i: task(i, 1000 + i) for i in range(2)})["tasks"] == [0, 1]
    assert paired.compare_rows(a, {i: _result(i, False, 0.1, 0.1) for i in range(3)})["num_tasks"] == 3
    assert paired.compare_many({"x": a, "y": {i: _result(i, i == 0, 0.1, 0.1) for i in range(3)}})["num_tasks"] == 3


def test_archived_rows_of_one_suite_still_pair():
    """The committed row archives: rows of one suite pair, with or without a recorded family
    (session 18's archive has none), and rows of another suite do not."""
    results = REPO / "benchmarks" / "results"
    s18 = paired.load_spec(f"{results / 'closed_loop_s18.json'}:registration")  # no 'family' field
    s20 = paired.load_spec(f"{results / 'closed_loop_s20.json'}:opencv")
    assert "family" not in s18[0] and s20[0]["family"] == "push"
    assert paired.compare_rows(s18, s20)["num_tasks"] == 50
    s38 = paired.load_spec(f"{results / 'rows_push_rebuilt_seed2_s38.json'}:registration_seed2")
    s39 = paired.load_spec(f"{results / 'rows_push_seed1_s39.json'}:registration_seed1")
    assert paired.compare_streams([(s38, s39), (s20, s39)])["num_tasks"] == 50
    multiobj = paired.load_spec(f"{results / 'multiobj_s21.json'}:dna")  # suite seed 2000
    with pytest.raises(ValueError, match=r"task 0 is another task.*seed 1000.*seed 2000"):
        paired.compare_rows(s20, multiobj)
