"""The `iaes` command: what a new user runs first."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from iaes_jax.cli import main


def test_help_of_every_command(capsys):
    """`iaes --help` is the first thing many users type (it used to crash on a '%' in a help text)."""
    from iaes_jax.cli import COMMANDS, build_parser

    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0 and "iaes-jax: online, lifelong neuro-evolution" in capsys.readouterr().out
    for command in COMMANDS:
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        assert done.value.code == 0, command
        assert f"usage: iaes {command}" in capsys.readouterr().out
    assert set(COMMANDS) == set(build_parser()._subparsers._group_actions[0].choices)


@pytest.mark.slow
def test_help_in_a_fresh_process():
    done = subprocess.run([sys.executable, "-m", "iaes_jax", "plot", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and "95 % bands" in done.stdout + subprocess.run(
        [sys.executable, "-m", "iaes_jax", "--help"], capture_output=True, text=True, timeout=120).stdout


@pytest.mark.parametrize("args, message", [
    (["show", "webots_epuck", "--out", "arena.txt"], "--out: expected a file ending in .png, .svg, .pdf"),
    (["show", "webots_epuck", "--out", "/proc/nowhere/a.png"], "--out: cannot create the folder '/proc/nowhere'"),
    (["plot", "x", "--out", "."], "--out: expected a file ending in"),
])
def test_output_paths_are_checked_first(args, message, capsys):
    assert main(args) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_an_output_folder_is_created(tmp_path, capsys):
    out = tmp_path / "new" / "folder" / "arena.png"
    assert main(["show", "webots_epuck", "--out", str(out)]) == 0 and out.is_file()


def test_params_lists_ranges_and_choices(capsys):
    assert main(["params", "iaes-hof"]) == 0
    out = capsys.readouterr().out
    assert "accepts" in out and "one of nearest, stimulation" in out and "a number > 0 or inf" in out
    assert "a number >= 0 and <= 1" in out  # p_reeval
    assert "one of concentration, window_mean, newest" in out and "an integer >= 2 and <= 1000" in out


def test_params_says_when_each_parameter_can_act(capsys):
    assert main(["params", "iaes"]) == 0
    out = capsys.readouterr().out
    acts, defaults = out.split("\nwhen each can act (docs/algorithms.md):\n")[1].split("\nat the defaults of iaes:\n")
    assert len(acts.splitlines()) == 26  # every parameter and capacity
    assert "  reselect                at a re-selection (degradation or exhaustion) in a Hall of Fame" in acts
    assert ("  reselect                cannot act: hof_size = 1: a re-selection has no other antibody to choose"
            in defaults.splitlines())
    assert any(line.startswith("  alpha                   acts only rarely: with hof_size = 1 and select = nearest")
               for line in defaults.splitlines())
    assert "  max_regions             acts only rarely: only when a new region is needed" in defaults
    assert main(["params", "iaes", "--generations", "20"]) == 0  # 20 generations cannot fill 32 slots
    defaults = capsys.readouterr().out.split("\nat the defaults of iaes, over 20 generations:\n")[1]
    assert ("  max_regions             cannot act: 20 generations create at most 20 regions: all fit in 32 slots, "
            "none is evicted") in defaults.splitlines()
    assert "  alpha                   cannot act: with hof_size = 1 and select = nearest" in defaults
    assert main(["params", "iaes", "--generations", "0"]) == 2
    assert "iaes params: error: --generations: expected an integer >= 1, got 0" in capsys.readouterr().err
    assert main(["params", "one-plus-one"]) == 0
    out = capsys.readouterr().out
    assert "when each can act" in out and "at the defaults" not in out  # nothing is inert there


def test_set_reaches_the_switches():
    from iaes_jax.algos import configure_each

    hof, plain = configure_each(["iaes-hof", "iaes"], {"reselect": "newest", "degrade_min_window": "3",
                                                        "promoted_concentration": "parent"}, "--set")
    assert hof.params["reselect"] == plain.params["reselect"] == "newest"
    assert hof.params["degrade_min_window"] == 3 and plain.params["promoted_concentration"] == "parent"


def test_envs_lists_both_arenas(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "webots_epuck" in out and "firebird_v" in out and "assumed:" in out


@pytest.mark.parametrize("arena", ["webots_epuck", "firebird_v"])
def test_show_writes_an_image(tmp_path, arena, capsys):
    out = tmp_path / f"{arena}.png"
    assert main(["show", arena, "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_show_svg_at_a_pose(tmp_path, capsys):
    out = tmp_path / "arena.svg"
    assert main(["show", "webots_epuck", "--out", str(out), "--pose", "1.2,1.2,-90", "--task", "oa"]) == 0
    assert out.read_text().lstrip().startswith("<?xml")


def test_show_rejects_a_pose_inside_a_box(tmp_path, capsys):
    assert main(["show", "webots_epuck", "--out", str(tmp_path / "x.png"), "--pose", "0.7688,0.5589,0"]) == 2
    assert "--pose: expected a pose where the robot (radius 0.037 m) is clear" in capsys.readouterr().err


def test_unknown_arena_is_a_clear_error(capsys):
    assert main(["show", "webots", "--out", "x.png"]) == 2
    assert "unknown arena 'webots': expected one of" in capsys.readouterr().err


@pytest.mark.slow
def test_rollout_reports_throughput(capsys):
    assert main(["rollout", "firebird_v", "--controllers", "8", "--steps", "5", "--repeats", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["controllers"] == 8 and report["steps"] == 5 and report["control_steps_per_s"] > 0
    assert report["arena"] == "firebird_v"


def test_rollout_rejects_bad_counts(capsys):
    assert main(["rollout", "--controllers", "0"]) == 2
    assert "--controllers: expected an integer >= 1, got 0" in capsys.readouterr().err


def _run_cli(*args):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run([sys.executable, "-m", "iaes_jax", *args], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.slow
def test_two_host_devices_give_the_same_numbers():
    args = ["rollout", "webots_epuck", "--controllers", "64", "--steps", "10", "--repeats", "1", "--json"]
    one = _run_cli(*args, "--devices", "1")
    two = _run_cli(*args, "--devices", "2")
    assert (one["devices"], two["devices"]) == (1, 2)
    for key in ("fitness_mean", "fitness_max", "contacts_mean"):
        assert one[key] == two[key]


@pytest.mark.slow
def test_bench_prints_one_json_line_per_measurement(capsys):
    assert main(["bench", "--runs", "8", "--generations", "2", "--steps", "3", "--backend", "all",
                 "--reference-runs", "2", "--algo", "one-plus-one"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["backend"] for line in lines] == ["jax", "numpy", "python"]
    jax_line = lines[0]
    assert jax_line["workload"]["runs"] == 8 and jax_line["workload"]["T"] == 3
    for key in ("control_steps_per_s", "substeps_per_s", "robot_s_per_wall_s", "compile_s", "steady_s",
                "peak_rss_mib", "versions", "devices"):
        assert key in jax_line
    assert lines[1]["jax_ratio"] > 0 and lines[2]["workload"]["runs"] == 2


@pytest.mark.slow
def test_bench_profile_times_the_whole_and_each_part_stubbed(capsys):
    from iaes_jax.bench import PARTS

    assert main(["bench", "--runs", "4", "--generations", "2", "--steps", "3", "--algo", "one-plus-one",
                 "--profile", "--no-progress"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line.get("part") for line in lines] == [None, lines[1]["part"], *PARTS]
    whole = lines[1]
    assert whole["part"].startswith("whole") and whole["median_s"] > 0 and whole["compile_s"] > 0
    for line in lines[2:]:
        assert line["part_s"] == pytest.approx(whole["median_s"] - line["stubbed_median_s"])
        assert "need not add up" in line["note"] and line["devices"] == whole["devices"]


def test_bench_stubs_are_undone():
    from iaes_jax import lifelong, rollout
    from iaes_jax.arena import sensors
    from iaes_jax.bench import PARTS, _stubbed

    before = (sensors.ir_distances, sensors.irradiance, rollout.act, rollout.drive_travel, rollout.noise_draws,
              dict(lifelong.FAMILIES))
    for part in PARTS:
        with _stubbed(part):
            during = (sensors.ir_distances, sensors.irradiance, rollout.act, rollout.drive_travel,
                      rollout.noise_draws, dict(lifelong.FAMILIES))
            assert during != before, part
    assert (sensors.ir_distances, sensors.irradiance, rollout.act, rollout.drive_travel, rollout.noise_draws,
            dict(lifelong.FAMILIES)) == before
    with pytest.raises(ValueError, match="unknown part 'gears'"):
        with _stubbed("gears"):
            pass


def test_bench_rejects_bad_input(capsys):
    assert main(["bench", "--runs", "0"]) == 2
    assert "--runs: expected an integer >= 1, got 0" in capsys.readouterr().err
    assert main(["bench", "--set", "epsilon=-1"]) == 2
    assert "parameter 'epsilon': expected a number > 0" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU core: one host device by default")
def test_python_api_uses_several_cpu_devices_even_after_import_jax():
    """iaes_jax.run(devices=2) used to fail with 'only 1 available' unless XLA_FLAGS was set by hand."""
    code = ("import jax, iaes_jax\n"
            "r = iaes_jax.run(iaes_jax.configure('iaes'), generations=2, replicates=2, steps=2, devices=2)\n"
            "print(jax.local_device_count(), r.timings['devices'])\n")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "IAES_HOST_DEVICES")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(os.cpu_count()), "2"]
    env["IAES_HOST_DEVICES"] = "1"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode != 0 and "start Python with IAES_HOST_DEVICES=2" in done.stderr


@pytest.mark.slow
def test_a_closed_pipe_ends_quietly():
    """Finding: `iaes ... | head -1` ended in a BrokenPipeError traceback."""
    done = subprocess.run(f"{sys.executable} -m iaes_jax sweep thesis_pt_oa --dry-run | head -1", shell=True,
                          capture_output=True, text=True, timeout=300)
    assert done.stdout.startswith("sweep 'thesis_pt_oa'")
    assert "Traceback" not in done.stderr and "BrokenPipeError" not in done.stderr, done.stderr
