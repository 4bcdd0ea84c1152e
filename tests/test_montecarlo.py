"""Monte Carlo on Dask: same results as serial, fault tolerance, resume, bad specs refused."""

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from sloshgen import mission
from sloshgen import montecarlo as mc

ROOT = Path(__file__).resolve().parents[1]


def load(extra_mc: str = "", replace: tuple = ()):
    text = mission.builtin_text().replace("duration = 20.0\nintegrator = \"rk4\"",
                                                     "duration = 12.0\nintegrator = \"rk4\"")
    text = text.replace("batch = 25", "batch = 4")
    for old, new in replace:
        assert old in text
        text = text.replace(old, new)
    path = Path(tempfile.mkdtemp()) / "test.toml"
    path.write_text(text + extra_mc)
    m = mission.load(path)
    study = m.dispersions()
    return m.vehicle, study, m.nominal_table(study)


@pytest.fixture(scope="module")
def lib():
    v, study, base = load()
    return mc.engine_library(v, study, base)


def strip(rows):
    return [{k: val for k, val in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def serial(lib, tmp_path_factory):
    v, study, base = load()
    return mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path_factory.mktemp("serial"), lib[0])


def test_samples_depend_only_on_seed_and_index():
    _, study, _ = load()
    a = [mc.sample(study, 3, i) for i in range(5)]
    b = [mc.sample(study, 3, i) for i in (4, 3, 2, 1, 0)][::-1]
    assert a == b
    assert mc.sample(study, 4, 0) != a[0]
    # the correlated group: dry mass and its inertia move together
    import numpy as np

    s = [mc.sample(study, 0, i) for i in range(400)]
    x = np.array([d["burn.dry_mass"] for d in s])
    y = np.array([d["burn.dry_inertia[1][1]"] for d in s])
    assert 0.7 < np.corrcoef(x, y)[0, 1] < 0.9
    flows = np.array([d["burn.tank.oxidizer.flow"] for d in s])
    assert np.all(np.abs(flows) <= 0.25)


@pytest.mark.parametrize("a, b", [(-2.5, 2.5), (-0.1, 3.0), (0.0, 1.0), (-5.0, 0.0), (-8.0, 0.1), (-1e-9, 1e-9)])
def test_the_truncated_normal_is_scipys(a, b):
    """Our quantile of the truncated normal (no scipy.stats import) against scipy's truncnorm.ppf
    on 2000 uniform draws, and a study's truncated draw against scipy's truncnorm.rvs from the same
    generator state."""
    from scipy.stats import truncnorm

    from sloshgen.mission.dispersions import truncated_normal_ppf

    q = np.random.default_rng(11).uniform(size=2000)
    ours = np.array([truncated_normal_ppf(float(x), a, b) for x in q])
    assert np.max(np.abs(ours - truncnorm.ppf(q, a, b))) < 1e-12 * max(1.0, abs(a), abs(b))
    assert np.all((ours >= a) & (ours <= b))
    _, study, _ = load()
    d = next(d for d in study.dispersions if d.distribution == "truncnormal")
    for i in range(20):
        rng = np.random.default_rng([5, i])
        for e in study.dispersions[:study.dispersions.index(d)]:  # the draws before it
            rng.standard_normal() if e.distribution == "normal" else rng.uniform()
        want = truncnorm.rvs(d.low / d.sigma, d.high / d.sigma, scale=d.sigma, random_state=rng)
        assert abs(mc.sample(study, 5, i)[d.target] - want) < 1e-15


def test_local_cluster_gives_exactly_the_serial_results(lib, serial, tmp_path):
    from distributed import Client, LocalCluster

    v, study, base = load()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        o = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0], client=client)
    assert len(o.rows) == 24 and [r["run"] for r in o.rows] == list(range(24))
    assert strip(o.rows) == strip(serial.rows)
    assert all(r["status"] == "ok" for r in o.rows)
    assert len({r["pitch_deg"] for r in o.rows}) == 24  # the dispersions do disperse


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie has exited)."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _killed_mid_study(lib, tmp_path, n_workers: int):
    """Run the study on a local cluster of ``n_workers``, killing one worker (the first by name)
    once a batch is on disk; the outcome and whether a worker was killed: its process gone (by its
    pid) while batches were still to come (fewer on disk than the study has)."""
    from distributed import Client, LocalCluster

    v, study, base = load()
    killed = []
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        def killer():
            bdir = tmp_path / "batches"
            deadline = time.time() + 60
            while time.time() < deadline:
                if bdir.exists() and len(list(bdir.glob("*.parquet"))) >= 1:
                    victim = sorted(client.scheduler_info()["workers"])[0]
                    pid = client.run(os.getpid, workers=[victim])[victim]
                    on_disk = len(list(bdir.glob("*.parquet")))
                    try:
                        client.run(os._exit, 1, workers=[victim])
                    except Exception:
                        pass
                    gone = time.time() + 10
                    while _alive(pid) and time.time() < gone:
                        time.sleep(0.05)
                    if not _alive(pid) and on_disk < 6:  # 24 runs in batches of 4: work was left
                        killed.append(victim)
                    return
                time.sleep(0.05)

        th = threading.Thread(target=killer)
        th.start()
        o = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0], client=client)
        th.join()
    return o, bool(killed)


def test_a_worker_killed_mid_study_loses_no_run(lib, serial, tmp_path):
    o, killed = _killed_mid_study(lib, tmp_path, 2)
    assert killed, "no worker was killed"
    assert strip(o.rows) == strip(serial.rows)


def test_resume_skips_finished_batches(lib, serial, tmp_path):
    v, study, base = load()
    import shutil

    first = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0])
    (tmp_path / "batches" / "batch-00002.parquet").unlink()
    again = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0], resume=True)
    assert again.computed_batches == [2] and len(again.skipped_batches) == 5
    assert strip(again.rows) == strip(first.rows) == strip(serial.rows)
    for resume in (True, False):  # another seed is another study: refused, resumed or not
        with pytest.raises(mc.MonteCarloError, match="another study .a different seed"):
            mc.execute(mc.Job(v, base, study, 8, lib[1]), 24, tmp_path, lib[0], resume=resume)
    # the same study again, without --resume: it replaces the batches, every one computed
    again = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0])
    assert len(again.computed_batches) == 6 and strip(again.rows) == strip(serial.rows)
    shutil.rmtree(tmp_path / "batches")


def test_resume_extends_a_study_to_more_runs_and_a_rerun_to_fewer_replaces(lib, serial, tmp_path):
    """Run i depends on (seed, i) only: 10 runs resumed to 24 (batches of 4: the partial last
    batch recomputed) are the rows of a fresh 24-run study; then 8 runs without --resume
    replace them, and the batches of the larger count are gone."""
    v, study, base = load()
    small = mc.execute(mc.Job(v, base, study, 7, lib[1]), 10, tmp_path, lib[0])
    assert strip(small.rows) == strip(serial.rows)[:10]
    more = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0], resume=True)
    assert strip(more.rows) == strip(serial.rows)
    assert more.skipped_batches == [0, 1] and more.computed_batches == [2, 3, 4, 5]
    fewer = mc.execute(mc.Job(v, base, study, 7, lib[1]), 8, tmp_path, lib[0])
    assert strip(fewer.rows) == strip(serial.rows)[:8]
    assert sorted(p.name for p in (tmp_path / "batches").iterdir()) == ["batch-00000.parquet", "batch-00001.parquet"]


def _rewritten_keeping_metadata(path):
    """Batch ``path`` with one pitch angle changed in its last digits and its metadata (provenance
    included) kept as it was: what a metadata check alone would take."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    rows = t.to_pylist()
    rows[0]["pitch_deg"] = rows[0]["pitch_deg"] + 1e-3
    pq.write_table(pa.Table.from_pylist(rows, schema=t.schema), path)


def _bit_flipped(path):
    """Batch ``path`` with one bit flipped inside the first double of its pitch column's data."""
    import pyarrow.parquet as pq

    data = bytearray(path.read_bytes())
    value = pq.read_table(path).column("pitch_deg")[0].as_py()
    at = bytes(data).find(np.float64(value).tobytes())
    assert at > 0
    data[at + 2] ^= 0x01  # a low mantissa bit: a plausible number, not a broken file
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("tamper", [_rewritten_keeping_metadata, _bit_flipped])
def test_resume_recomputes_a_batch_whose_data_was_changed(lib, serial, tmp_path, tamper):
    v, study, base = load()
    mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0])
    tamper(tmp_path / "batches" / "batch-00001.parquet")
    again = mc.execute(mc.Job(v, base, study, 7, lib[1]), 24, tmp_path, lib[0], resume=True)
    assert again.computed_batches == [1] and again.damaged_batches == [1]
    assert strip(again.rows) == strip(serial.rows)


def test_failed_runs_are_recorded_not_fatal(lib, tmp_path):
    extra = ('\n[[montecarlo.dispersion]]\ntarget = "drift.baumgarte[0]"\ndistribution = "uniform"\n'
             'low = 0.0\nhigh = 3000.0\n')
    v, study, base = load(extra, replace=(('target = "burn.tank.fuel.fill"\ndistribution = "normal"\nsigma = 0.03',
                                           'target = "burn.tank.fuel.fill"\ndistribution = "normal"\nsigma = 2.0'),))
    o = mc.execute(mc.Job(v, base, study, 1, lib[1]), 16, tmp_path, lib[0])
    status = [r["status"] for r in o.rows]
    errors = " ".join(r["error"] for r in o.rows)
    assert len(o.rows) == 16 and "ok" in status and "failed" in status
    assert "non-finite" in errors  # RK4 unstable under a huge Baumgarte gain
    assert "fill" in errors  # a sampled fill height the tank model refuses
    s = mc.statistics(o, v)
    assert s["failed"] == status.count("failed") and s["ok"] + s["failed"] == 16


BAD = [
    ('target = "burn.tank.fuel.fill"', 'target = "burn.tank.fuel.colour"', "unknown parameter 'burn.tank.fuel.colour'"),
    ("sigma = 0.03\n\n[[montecarlo.dispersion]]\ntarget = \"burn.tank.fuel.fill\"",
     "sigma = -0.03\n\n[[montecarlo.dispersion]]\ntarget = \"burn.tank.fuel.fill\"",
     "montecarlo.dispersion[0].sigma: a standard deviation must not be negative"),
    ("low = -0.25\nhigh = 0.25", "low = 0.05\nhigh = 0.25", "montecarlo.dispersion[2]: bounds [0.05, 0.25] on the offset exclude the mean"),
    ("low = -0.05\nhigh = 0.05", "low = 0.05\nhigh = -0.05", "montecarlo.dispersion[5].low: must be below high"),
    ('distribution = "uniform"\nlow = 0.0\nhigh = 1.5', 'distribution = "cauchy"\nlow = 0.0\nhigh = 1.5',
     "montecarlo.dispersion[7].distribution: expected one of"),
    ("correlation = [[1.0, 0.8, 0.8], [0.8, 1.0, 0.9], [0.8, 0.9, 1.0]]",
     "correlation = [[1.0, 0.99, -0.99], [0.99, 1.0, 0.99], [-0.99, 0.99, 1.0]]",
     "montecarlo.group[0].correlation: not positive definite"),
    ('scenario = "switch"\nduration = 20.0', 'scenario = "hover"\nduration = 20.0', "montecarlo.scenario: no scenario 'hover'"),
]


@pytest.mark.parametrize("old,new,fragment", BAD, ids=[b[2].split(":")[0] for b in BAD])
def test_bad_dispersion_spec_is_refused_in_one_line(tmp_path, old, new, fragment):
    text = mission.builtin_text()
    assert old in text, old
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text.replace(old, new, 1))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--config", str(cfg),
                        "--runs", "4", "--workers", "0", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2, p.stderr
    assert fragment in p.stderr and p.stderr.strip().count("\n") == 0 and "Traceback" not in p.stderr
    assert not out.exists()


def test_montecarlo_cli_on_a_local_cluster(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(mission.builtin_text().replace("duration = 20.0\nintegrator = \"rk4\"",
                                                              "duration = 12.0\nintegrator = \"rk4\""))
    out = tmp_path / "mc"
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--config", str(cfg),
                        "--runs", "30", "--seed", "5", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    names = {f.name for f in out.iterdir()}
    assert {"results.parquet", "summary.json", "study.json", "batches", "histograms.png", "scatter.png"} <= names
    import pyarrow.parquet as pq

    t = pq.read_table(out / "results.parquet")
    assert t.num_rows == 30 and "d:burn.tank.oxidizer.fill" in t.column_names
    assert "pitch_deg" in t.column_names and "peak_deflection_fuel_deg" in t.column_names
    assert "attitude_error_deg" in p.stdout and "p95" in p.stdout
    # the table says which rows are errors against the nominal run and which are peaks over the run
    assert "terminal error vs nominal" not in p.stdout
    assert "(*_error: at the end, against the nominal run; peak_*: the largest over the run)" in p.stdout


def test_montecarlo_cli_on_an_existing_scheduler(tmp_path):
    from distributed import LocalCluster

    cfg = tmp_path / "c.toml"
    cfg.write_text(mission.builtin_text().replace("duration = 20.0\nintegrator = \"rk4\"",
                                                              "duration = 12.0\nintegrator = \"rk4\""))
    out = tmp_path / "mc"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--config", str(cfg),
                            "--runs", "8", "--scheduler", cl.scheduler_address, "--quiet", "--out", str(out),
                            "--no-plots"], capture_output=True, text=True, cwd=ROOT,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == 8 and s["workers"].startswith("scheduler tcp://")


def test_the_local_workers_keep_no_statistical_profile():
    """distributed's profiler kept a call tree per second for 1000 s in every worker: the workers
    grew per batch for a profile nobody reads. Off in the command's local cluster, a worker
    restarted by its nanny included; the rest of the workers' configuration is distributed's."""
    def profiled(dask_worker):
        import dask

        return ("profile" in dask_worker.periodic_callbacks, len(dask_worker.profile_history),
                dask.config.get("distributed.admin.low-level-log-length"))

    with mc._client(mc.Resources(workers=1), lambda msg: None) as client:
        assert list(client.run(profiled).values()) == [(False, 0, 1000)]
        client.restart()
        assert list(client.run(profiled).values()) == [(False, 0, 1000)]


def test_unreachable_scheduler_is_refused_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--runs", "2", "--scheduler",
                        "tcp://127.0.0.1:9", "--quiet", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2 and "--scheduler" in p.stderr and p.stderr.strip().count("\n") == 0


def test_the_only_worker_killed_costs_its_batch_not_the_run(lib, serial, tmp_path):
    """The engine library travels with each task: a replacement worker has it (a library scattered
    to the only worker died with it and cancelled every task)."""
    o, killed = _killed_mid_study(lib, tmp_path, 1)
    assert killed, "the worker was not killed"
    assert strip(o.rows) == strip(serial.rows)


def test_a_scheduler_without_workers_is_refused_in_one_line(tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cl:
        p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "montecarlo", "--runs", "2", "--scheduler",
                            cl.scheduler_address, "--quiet", "--out", str(tmp_path / "o")],
                           capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                           timeout=120)
    assert p.returncode == 2, p.stderr
    assert "no worker is attached" in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0, p.stderr
    assert not (tmp_path / "o").exists()


def test_the_attitude_error_is_the_angle_of_a_rotation():
    """Checked against scipy's rotations (another implementation): random attitudes, and 3-2-1
    angles that wrap (yaw 179 deg against -179 deg: 2 deg, where the norm of the angle
    differences said 358)."""
    import pyarrow as pa
    from scipy.spatial.transform import Rotation

    from sloshgen.dynamics.attitude import dcm_from_euler_321_stack, rotation_angle

    rng = np.random.default_rng(3)
    a = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(200, 3))
    b = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(200, 3))
    ra, rb = Rotation.from_euler("ZYX", a), Rotation.from_euler("ZYX", b)
    assert np.allclose(dcm_from_euler_321_stack(a), ra.as_matrix(), atol=1e-14)
    want = (ra.inv() * rb).magnitude()
    assert np.allclose(rotation_angle(ra.as_matrix(), rb.as_matrix()), want, atol=1e-12)
    tiny = Rotation.from_rotvec([1e-9, 0, 0])
    assert abs(rotation_angle(ra.as_matrix()[0], (ra[0] * tiny).as_matrix()) - 1e-9) < 1e-15
    v, _, _ = load()
    cols = {"run": [0, 1], "status": ["ok", "ok"], "yaw_deg": [-179.0, 10.0], "pitch_deg": [0.0, 0.0],
            "roll_deg": [0.0, 0.0]}
    nominal = {"yaw_deg": 179.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    for j in range(3):
        for k in (f"omega_body_{j}_deg_s", f"v_op_{j}_m_s", f"r_op_{j}_m"):
            cols[k], nominal[k] = [0.0, 0.0], 0.0
    for tk in v.tanks:
        cols[f"peak_deflection_{tk.name}_deg"] = [0.0, 0.0]
    o = mc.study.Outcome(pa.table(cols), nominal, [], [], 0.0)
    att = mc.report.terminal_errors(o, v)["attitude_error_deg"]
    assert np.allclose(att, [2.0, 169.0])


def test_per_run_metrics_are_a_plain_simulate_of_the_sampled_scenario(serial):
    """Each row's metrics against `simulate` of that run's own scenario (the dispersions sampled
    for its index, applied to the nominal table, flown through sloshgen.simulation and measured
    by results.derive): the batch's bookkeeping (which row, which sample, which end) is checked by
    an unbatched run of the same scenario."""
    from sloshgen import kernels
    from sloshgen.mission.dispersions import add_offset, copy_table, sample
    from sloshgen.mission.scenario import param_sizes, parse
    from sloshgen.simulation import results
    from sloshgen.simulation import run as sim

    v, study, base = load()
    for row in [serial.rows[i] for i in (0, 5, 23)]:
        raw = copy_table(base)
        offsets = sample(study, 7, row["run"])
        assert {t: row[f"d:{t}"] for t in study.targets} == offsets
        for t, val in offsets.items():
            add_offset(raw, t, val)
        sc = parse(study.scenario, raw, v, param_sizes(v), consistency=False)
        r = sim.run(v, sc)
        d = results.evaluate(r, kernels.prepare(v).external("invariants"))
        assert abs(d.get("pitch")[-1] - row["pitch_deg"]) < 1e-9
        for j in range(3):
            assert abs(d.get(f"omega_body[{j}]")[-1] - row[f"omega_body_{j}_deg_s"]) < 1e-9
            assert abs(d.get(f"r_op_inertial[{j}]")[-1] - row[f"r_op_{j}_m"]) < 1e-6
        for tk in v.tanks:
            assert abs(np.max(d.get(f"deflection_{tk.name}")) - row[f"peak_deflection_{tk.name}_deg"]) < 1e-9
            assert abs(d.get(f"deflection_{tk.name}")[-1] - row[f"final_deflection_{tk.name}_deg"]) < 1e-9
