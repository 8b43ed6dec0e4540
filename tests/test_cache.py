"""The persistent cache: where it is, `iaes cache info|clear`, the dry run's calibration, and
records that are the same bits whether their programs were compiled or loaded from it."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from iaes_jax import cache
from iaes_jax.cli import main
from iaes_jax.sweep import open_store

from .conftest import TINY


def test_the_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.DIR_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "iaes-jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "iaes-jax"
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path / "mine"))
    assert cache.cache_dir() == tmp_path / "mine"
    for value, on in (("", True), ("0", True), ("1", False), ("yes", False)):
        monkeypatch.setenv(cache.OFF_ENV, value)
        assert cache.cache_enabled() is on


def test_use_cache_sets_jax_options_before_and_after_jax_starts(monkeypatch, tmp_path):
    import jax

    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    source = cache.source_digest()[:16]
    assert cache._jax_options(True) == {"jax_enable_compilation_cache": True,
                                        "jax_compilation_cache_dir": str(tmp_path / "xla" / source),
                                        "jax_persistent_cache_min_compile_time_secs": 0.0,
                                        "jax_persistent_cache_min_entry_size_bytes": -1}
    assert jax.config.jax_enable_compilation_cache is True  # set by importing iaes_jax (conftest)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0
    code = ("import os, iaes_jax; from iaes_jax.cache import use_cache; use_cache(False); "
            "print(os.environ['JAX_ENABLE_COMPILATION_CACHE'], os.environ['IAES_NO_CACHE'], "
            "os.environ['JAX_COMPILATION_CACHE_DIR'])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, cache.DIR_ENV: str(tmp_path)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["false", "1", str(tmp_path / "xla" / source)]


def _fill(root):
    (root / "xla" / "0123456789abcdef").mkdir(parents=True)
    (root / "xla" / "0123456789abcdef" / "jit_f-abc-cache").write_bytes(b"x" * 1000)
    (root / "xla" / "jit_g-def-cache").write_bytes(b"y" * 48)  # the flat layout of 0.2.0
    (root / "programs" / "0123456789abcdef").mkdir(parents=True)
    (root / "programs" / "0123456789abcdef" / "f00d.pkl").write_bytes(b"z" * 10)
    (root / "notes.txt").write_text("not ours")
    cache.save_calibration("cpu x2", {"control_steps_per_s_per_device": 1e6})


def test_cache_info_and_clear_remove_only_the_caches_files(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    _fill(tmp_path)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert f"directory: {tmp_path}" in out and "\non\n" in out
    assert "2 compiled program(s), 1 compile group(s) kept whole" in out and "1 measured throughput(s)" in out
    assert main(["cache", "clear"]) == 0
    out = capsys.readouterr().out
    assert re.search(rf"removed 2 compiled program\(s\), 1 compile group\(s\) kept whole and 1 measured "
                     rf"throughput\(s\), 0.0 MiB, from {tmp_path}", out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    monkeypatch.setenv(cache.OFF_ENV, "1")
    assert main(["cache", "info"]) == 0
    assert "off ($IAES_NO_CACHE is set)" in capsys.readouterr().out


def test_calibrations_are_kept_per_key_and_a_damaged_file_is_named(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    assert cache.calibration("a") is None
    cache.save_calibration("a", {"rate": 1})
    cache.save_calibration("b", {"rate": 2})
    assert cache.calibration("a") == {"rate": 1} and cache.calibration("b") == {"rate": 2}
    assert json.loads((tmp_path / "calibration.json").read_text()) == {"a": {"rate": 1}, "b": {"rate": 2}}
    (tmp_path / "calibration.json").write_text("{not json")
    with pytest.raises(cache.CacheError, match=r"calibration.json: cannot be read as JSON .*iaes cache clear"):
        cache.calibration("a")
    monkeypatch.setenv(cache.OFF_ENV, "1")
    assert cache.calibration("a") is None  # the cache off: nothing read, nothing written
    cache.save_calibration("c", {"rate": 3})
    assert (tmp_path / "calibration.json").read_text() == "{not json"


def test_the_dry_run_measures_its_rate_once_and_keeps_it(measured_rate, tmp_path, monkeypatch):
    from iaes_jax.sweep import estimate, load_sweep
    from iaes_jax.sweep.runner import dry_run_report

    (tmp_path / "tiny.toml").write_text(TINY)
    spec = load_sweep(tmp_path / "tiny.toml")
    lifelong = 1e6 * estimate.LIFELONG_PER_ROLLOUT
    first = dry_run_report(spec, 4, 2)
    assert measured_rate == [2]
    assert f"throughput: {lifelong:.3g} lifelong control steps/s per device, measured " in first
    assert "x2, jax " in first and "`iaes cache clear` measures again" in first
    kept = json.loads((tmp_path / "rate-cache" / "calibration.json").read_text())
    assert list(kept) == [estimate.key(2)] and kept[estimate.key(2)]["steps_per_s_per_device"] == lifelong
    line = next(x for x in first.splitlines() if x.startswith("throughput"))
    assert line in dry_run_report(spec, 4, 2) and measured_rate == [2]  # kept: not measured again
    dry_run_report(spec, 4, 1)
    assert measured_rate == [2, 1]  # another device count: another measurement
    monkeypatch.setenv(cache.OFF_ENV, "1")
    off = dry_run_report(spec, 4, 2)
    assert "throughput: 5e+05 lifelong control steps/s per device, the default rate (not measured: the cache is off)" \
        in off and measured_rate == [2, 1]


def test_the_calibration_rollout_gives_a_rate():
    from iaes_jax.sweep.estimate import measure

    assert measure(1, runs_per_device=2, steps=2, repeats=1) > 0


def _sweep(tmp_path, out, *flags, sweep="tiny.toml"):
    """``iaes sweep SWEEP --out OUT`` in a new process, with the cache in ``tmp_path/cache``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XLA_FLAGS", "JAX_"))}
    env[cache.DIR_ENV] = str(tmp_path / "cache")
    return subprocess.run([sys.executable, "-m", "iaes_jax", "sweep", str(tmp_path / sweep), "--out", str(out),
                           "--no-progress", *flags], capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.slow
def test_records_are_the_same_bits_compiled_or_loaded_from_the_cache(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY)
    first = _sweep(tmp_path, tmp_path / "first")
    assert first.returncode == 0, first.stderr
    n = int(re.search(r"0 of (\d+) programs from the compile cache", first.stdout).group(1))
    kept = sorted((tmp_path / "cache" / "programs").rglob("*.pkl"))
    assert len(kept) == 1  # TINY is one compile group: its init and block programs, kept whole
    second = _sweep(tmp_path, tmp_path / "second")  # loads them: nothing traced
    assert second.returncode == 0, second.stderr
    assert f"{n} of {n} programs from the compile cache" in second.stdout
    kept[0].write_bytes(kept[0].read_bytes()[:1000])  # a torn entry: traced, compiled and kept again
    torn = _sweep(tmp_path, tmp_path / "torn")
    assert torn.returncode == 0, torn.stderr
    assert f"{n - 2} of {n} programs from the compile cache" in torn.stdout  # init and block: jax does not hold them
    assert kept == sorted((tmp_path / "cache" / "programs").rglob("*.pkl"))
    again = _sweep(tmp_path, tmp_path / "again")  # the entry is whole again
    assert again.returncode == 0 and f"{n} of {n} programs from the compile cache" in again.stdout
    # Finding: a group of another block length, whose init program jax's cache already held, was
    # never kept whole (an executable that jax loaded serialises without its kernels)
    (tmp_path / "longer.toml").write_text(TINY.replace("generations = 12", "generations = 20"))
    counts = []
    for name in ("longer1", "longer2"):
        longer = _sweep(tmp_path, tmp_path / name, sweep="longer.toml")
        assert longer.returncode == 0, longer.stderr
        counts.append(tuple(map(int, re.search(r"(\d+) of (\d+) programs from the compile cache", longer.stdout).groups())))
    m = counts[0][1]
    assert counts == [(m - 2, m), (m, m)]  # init and block compiled (the others from jax's cache), then loaded
    off = _sweep(tmp_path, tmp_path / "off", "--no-cache")
    assert off.returncode == 0, off.stderr
    assert "compile cache off" in off.stdout
    stores = [open_store(tmp_path / name) for name in ("first", "second", "torn", "off")]
    for store in stores[1:]:
        assert store.records.keys() == stores[0].records.keys()
        for key, value in stores[0].records.items():
            assert value.dtype == store.records[key].dtype and value.tobytes() == store.records[key].tobytes(), key
        for run in range(len(store.runs)):
            for key, value in stores[0].final_state(run).items():
                assert np.array_equal(value, store.final_state(run)[key]), (run, key)


@pytest.mark.slow
def test_a_group_is_kept_whole_after_a_profile_compiled_it_and_never_kept_from_what_jax_served(monkeypatch, tmp_path):
    """Finding (CI): ``iaes bench --profile`` compiled its unstubbed variant, and every stub's
    init program, as the package's own programs and jax wrote them to its cache; a later group
    with the same init program got jax's executable, which serialises without its kernels, and
    the entry kept from it failed at its first run ("Function ... not found")."""
    import jax

    from iaes_jax import batch
    from iaes_jax.algos import configure
    from iaes_jax.arena.spec import load_arena
    from iaes_jax.devices import run_sharding
    from iaes_jax.schedule import constant_schedule

    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path / "first"))  # the kept entries; jax's cache is the session's
    spec = load_arena("webots_epuck")
    config = configure("one-plus-one")
    static = batch.run_static([config], spec, 7)
    schedule = constant_schedule(spec, "oa", 3)
    # 11 runs (12 padded) of 7 control steps: no other test's programs, whose jax entries (written
    # here) could keep them from being kept whole
    keys, params = batch.run_inputs([config] * 11, list(range(11)), 5)
    sharding = run_sharding()

    def records():
        batch._PROGRAMS.clear()
        jax.clear_caches()  # else jit hands back the executable it compiled before
        return batch.execute(static, keys, params, schedule, sharding)[0]

    def kept(name):
        return list((tmp_path / name).rglob("*.pkl"))

    with cache.patched_code():  # the profile's unstubbed variant: jax writes it, under names of its own
        profiled = records()
    compiled = records()
    assert len(kept("first")) == 1  # compiled here, not served by jax: kept whole
    loaded = records()  # from the entry (it would fail at its first run if kept without its kernels)
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path / "second"))
    with monkeypatch.context() as patch:
        patch.setattr(batch, "_keepable", lambda static: False)  # compiled without a key: jax writes it
        unkept = records()
    hits = cache.compile_counts()["hits"]
    served = records()  # keepable now, but jax's cache serves the compile
    assert cache.compile_counts()["hits"] > hits and not kept("second")  # so it is not kept
    again = records()  # and compiled (from jax's cache) again, not loaded from a kernel-less entry
    for key, value in profiled.items():
        for other in (compiled, loaded, unkept, served, again):
            assert value.tobytes() == other[key].tobytes(), key


def test_no_cache_is_a_flag_of_every_command_that_computes():
    from iaes_jax.cli import build_parser

    parser = build_parser()
    for argv in (["rollout"], ["run"], ["sweep", "f.toml"], ["rerun", "d", "0"], ["replay", "d", "0", "--out", "a.png"],
                 ["baseline", "--out", "d"], ["bench"]):
        assert parser.parse_args(argv + ["--no-cache"]).no_cache is True
        assert parser.parse_args(argv).no_cache is False


def test_whole_programs_are_kept_for_our_families_only_and_never_for_patched_code(monkeypatch, tmp_path):
    import types

    from iaes_jax import batch
    from iaes_jax.algos import FAMILIES, configure
    from iaes_jax.arena.spec import load_arena

    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    static = batch.run_static([configure("iaes", {})], load_arena("webots_epuck"), 5)
    assert batch._keepable(static)
    monkeypatch.setitem(FAMILIES, "plugin", types.ModuleType("my_plugin"))
    assert not batch._keepable(type(static)("plugin", static.algo, static.evaluation))
    key = cache.program_key("test", 1)
    assert key != cache.program_key("test", 2) and len(key) == 64
    path = cache._program_path(key)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a pickle")
    assert cache.stored_programs(key) is None  # unreadable: as if there were none
    import pickle

    path.write_bytes(pickle.dumps({"key": key, "out_info": None, "programs": []}))
    assert cache.stored_programs(key)["key"] == key
    assert cache.stored_programs(cache.program_key("test", 2)) is None
    with cache.patched_code():  # e.g. `iaes bench --profile`: nothing looked up, nothing kept
        assert cache.stored_programs(key) is None
        cache.save_programs(cache.program_key("test", 3), [], None)
    assert not cache._program_path(cache.program_key("test", 3)).exists()

    def refused(*_):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(cache.os, "replace", refused)  # a directory that cannot be written: a warning
    with pytest.warns(UserWarning, match=r"\.pkl: cannot be written \(Permission denied\); the programs are not kept"):
        cache.save_programs(cache.program_key("test", 4), [], {})
    assert not list(path.parent.glob(".*.tmp"))  # and no temporary file left behind


def test_only_the_most_recently_used_groups_are_kept_whole(monkeypatch, tmp_path):
    """Finding: every distinct (group, padded runs, block length) added an entry, without bound."""
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    monkeypatch.setattr(cache, "KEPT_GROUPS", 2)
    keys = [cache.program_key("test", i) for i in range(3)]
    for age, key in enumerate(keys[:2]):
        cache.save_programs(key, [], {})
        os.utime(cache._program_path(key), (1000 + age, 1000 + age))
    assert cache.stored_programs(keys[0])["key"] == keys[0]  # used: now the newest
    cache.save_programs(keys[2], [], {})
    assert [cache._program_path(k).exists() for k in keys] == [True, False, True]


def test_entries_of_old_source_versions_are_pruned(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.DIR_ENV, str(tmp_path))
    current = cache.source_digest()[:16]
    for root in ("xla", "programs"):
        for age, name in enumerate(["old3", "old2", "old1", current]):
            (tmp_path / root / name).mkdir(parents=True)
            (tmp_path / root / name / "entry-cache").write_bytes(b"x")
            os.utime(tmp_path / root / name, (1000 + age, 1000 + age))
    (tmp_path / "xla" / "jit_f-abc-cache").write_bytes(b"flat layout")
    (tmp_path / "xla" / "notes.txt").write_text("not ours")
    cache._prune_sources()
    for root in ("xla", "programs"):
        kept = sorted(p.name for p in (tmp_path / root).iterdir())
        assert kept == sorted([current, "old1", "old2"] + (["notes.txt"] if root == "xla" else []))
