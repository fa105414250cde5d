"""The auto-labeling job: the SQLite ledger's claim rules, and the flow on a real inbox (tiny
synthetic images with their depth maps): every image ends in the outbox exactly once, also when
the job is killed between two images, an output written just before a crash is not redone, and
an image without its sidecar waits."""

from __future__ import annotations

import json
import multiprocessing
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from refineany3d.io import load_omni3d
from refineany3d.jobs.inbox import output_path, scan_inbox
from refineany3d.jobs.ledger import Ledger, new_owner

from .flowkit import N_IMAGES, PY, REPO, flow_env

# ---------------------------------------------------------------- the ledger


def dead_owner() -> str:
    """An owner string of a process of this host that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return new_owner().rsplit(":", 2)[0] + f":{p.pid}:deadbeef"


def test_claim_done_and_a_rerun_skips(tmp_path):
    with Ledger(tmp_path / "l.sqlite") as led:
        assert led.claim("h1", "a.jpg").ok and led.state("h1") == "claimed"
        assert led.claim("h1", "a.jpg").reason == "busy"  # our own live claim is not taken twice
        led.done("h1", "out/a.json")
    with Ledger(tmp_path / "l.sqlite") as again:
        c = again.claim("h1", "a.jpg")
        assert not c.ok and c.reason == "done" and c.attempts == 1
        assert [e["event"] for e in again.events("h1")] == ["claim", "done"]
        assert again.counts() == {"claimed": 0, "done": 1, "failed": 0}
        assert again.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_a_claim_of_a_dead_process_is_taken_over_a_live_one_is_not(tmp_path):
    path = tmp_path / "l.sqlite"
    with Ledger(path, owner=dead_owner()) as crashed:
        assert crashed.claim("h1", "a.jpg").ok
    with Ledger(path, owner=new_owner().rsplit(":", 2)[0] + ":1:alive") as init_owned:  # pid 1 is alive
        assert init_owned.claim("h2", "b.jpg").ok
    with Ledger(path) as led:
        c = led.claim("h1", "a.jpg")
        assert c.ok and c.reason == "takeover" and c.attempts == 2
        assert led.claim("h2", "b.jpg").reason == "busy"
        with pytest.raises(RuntimeError, match="not claimed by"):
            led.done("h2", "x.json")  # only the owner may finish an item


def test_a_failed_item_is_retried_until_max_attempts(tmp_path):
    with Ledger(tmp_path / "l.sqlite", max_attempts=2) as led:
        assert led.claim("h", "a.jpg").ok
        led.fail("h", "DataError: bad sidecar")
        assert led.claim("h", "a.jpg").ok
        led.fail("h", "DataError: bad sidecar")
        c = led.claim("h", "a.jpg")
        assert not c.ok and c.reason == "gave-up" and led.rows("failed")[0]["error"].startswith("DataError")


def claim_all(args) -> list[str]:
    path, digests = args
    with Ledger(path) as led:
        return [d for d in digests if led.claim(d, d).ok]


def test_two_processes_never_claim_the_same_item(tmp_path):
    path, digests = str(tmp_path / "l.sqlite"), [f"h{i:03d}" for i in range(60)]
    Ledger(path).close()
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        a, b = pool.map(claim_all, [(path, digests), (path, digests[::-1])])
    assert sorted(a + b) == digests  # every item claimed once, by exactly one process


# ---------------------------------------------------------------- the flow on a real inbox


def run_job(job: dict, api_url: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "flows.autolabel", "--once", "--params", str(job["params"])],
        cwd=REPO,
        env=flow_env(api_url, **env),
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_killed_between_two_images_each_image_is_processed_exactly_once(job, prefect_server):
    first = run_job(job, prefect_server, REFINEANY3D_JOB_CRASH_AFTER="1")
    assert first.returncode == -signal.SIGKILL, first.stderr[-2000:]
    with Ledger(job["ledger"]) as led:
        assert led.counts() == {"claimed": 0, "done": 1, "failed": 0}
    assert len(list(job["outbox"].glob("*.json"))) == 1
    second = run_job(job, prefect_server)
    assert second.returncode == 0, second.stderr[-2000:]
    assert f"{N_IMAGES} images in the inbox (1 done before" in second.stdout
    items, _ = scan_inbox(job["inbox"])
    with Ledger(job["ledger"]) as led:
        rows = led.rows()
        assert len(rows) == N_IMAGES and {r["state"] for r in rows} == {"done"}
        assert all(r["attempts"] == 1 for r in rows)  # nobody processed an image twice
        assert sorted(e["digest"] for e in led.events() if e["event"] == "done") == sorted(i.digest for i in items)
    outputs = sorted(job["outbox"].glob("*.json"))
    assert outputs == sorted(output_path(job["outbox"], i) for i in items)
    for item, out in zip(sorted(items, key=lambda i: output_path(job["outbox"], i)), outputs):
        ds = load_omni3d(out)  # a valid Omni3D dataset JSON
        assert ds.info["source_digest"] == item.digest and ds.images[0]["file_path"] == item.name
        n_objects = len(json.loads(item.sidecar.read_text())["objects"])
        assert len(ds.annotations) + ds.info["autolabel_rejects"] == n_objects  # kept + rejected = in
        assert ds.annotations and all(a["refine"]["backend"] == ds.info["refine_backend"] for a in ds.annotations)
    third = run_job(job, prefect_server)
    assert third.returncode == 0 and f"({N_IMAGES} done before" in third.stdout


def test_an_output_written_before_a_crash_is_recovered_not_redone(job, prefect_server):
    assert run_job(job, prefect_server).returncode == 0
    items, _ = scan_inbox(job["inbox"])
    victim = items[0]
    with Ledger(job["ledger"]) as led:  # the crash: output on disk, ledger row still claimed by a dead process
        led.db.execute(
            "UPDATE items SET state = 'claimed', owner = ?, done_at = NULL WHERE digest = ?",
            (dead_owner(), victim.digest),
        )
    before = output_path(job["outbox"], victim).stat().st_mtime_ns
    again = run_job(job, prefect_server)
    assert again.returncode == 0 and "1 recovered" in again.stdout, again.stdout
    assert output_path(job["outbox"], victim).stat().st_mtime_ns == before  # not processed again
    with Ledger(job["ledger"]) as led:
        assert [e["event"] for e in led.events(victim.digest)][-1] == "recovered"


def test_an_image_without_its_sidecar_waits(job, prefect_server):
    sidecar = job["inbox"] / Path(job["names"][0]).with_suffix(".json")
    held = sidecar.read_bytes()
    sidecar.unlink()
    res = run_job(job, prefect_server)
    assert res.returncode == 0 and "1 waiting for a sidecar" in res.stdout and f"{N_IMAGES - 1} processed" in res.stdout
    sidecar.write_bytes(held)
    res = run_job(job, prefect_server)
    assert res.returncode == 0 and "1 processed" in res.stdout
    assert len(list(job["outbox"].glob("*.json"))) == N_IMAGES
