"""The same campaign on every engine: serially, a process pool, a two-worker Dask cluster."""

import pytest

from robochlam_nodes.campaign.errors import CampaignError
from robochlam_nodes.campaign.runner import Engine, Options, run_campaign, table_csv
from robochlam_nodes.campaign.spec import load_campaign

pytestmark = pytest.mark.slow  # each module builds campaigns of virtual sweeps

NO_FIT = Options(fit=False)


@pytest.fixture(scope="module")
def serial_table(small_campaign, tmp_path_factory):
    folder, _, _ = small_campaign
    out = tmp_path_factory.mktemp("serial") / "out"
    return run_campaign(load_campaign(folder), out, Engine("serial"), NO_FIT, figure=False)


def test_a_pool_of_two_processes_gives_the_serial_table_bit_for_bit(small_campaign,
                                                                     serial_table, tmp_path):
    folder, _, _ = small_campaign
    pooled = run_campaign(load_campaign(folder), tmp_path / "out", Engine("pool", jobs=2),
                          NO_FIT, figure=False)
    assert len(pooled.ran) == 2
    assert table_csv(pooled.rows) == table_csv(serial_table.rows)
    assert pooled.rows == serial_table.rows
    assert pooled.summary["chi2"] == serial_table.summary["chi2"]


def test_a_pool_stopped_early_keeps_what_finished_and_runs_nothing_new(small_campaign,
                                                                      tmp_path):
    from robochlam_nodes.campaign.errors import CampaignInterrupted

    folder, _, _ = small_campaign
    with pytest.raises(CampaignInterrupted):
        run_campaign(load_campaign(folder), tmp_path / "out", Engine("pool", jobs=2), NO_FIT,
                     stop=lambda: True)
    # Running tasks were awaited and cached; none was started after the stop.
    assert len(list((tmp_path / "out" / "cache").glob("*.json"))) <= 2


def test_a_two_worker_local_cluster_gives_the_same_table_bit_for_bit(small_campaign,
                                                                     serial_table, tmp_path):
    distributed = pytest.importorskip(
        "distributed", reason="the optional Dask engine needs requirements/cluster.txt")
    folder, _, _ = small_campaign
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  worker_dashboard_address=None) as cluster:
        result = run_campaign(load_campaign(folder), tmp_path / "out",
                              Engine("dask", scheduler=cluster.scheduler_address), NO_FIT,
                              figure=False)
    assert len(result.ran) == 2
    assert table_csv(result.rows) == table_csv(serial_table.rows)
    assert result.rows == serial_table.rows
    assert result.summary["engine"] == {"name": "dask", "jobs": None,
                                        "scheduler": cluster.scheduler_address}


def test_an_unreachable_scheduler_is_a_clear_error(small_campaign, tmp_path):
    pytest.importorskip("distributed", reason="the optional Dask engine is not installed")
    folder, _, _ = small_campaign
    with pytest.raises(CampaignError, match="cannot reach the Dask scheduler"):
        run_campaign(load_campaign(folder), tmp_path / "out",
                     Engine("dask", scheduler="tcp://127.0.0.1:9", connect_timeout_s=2.0),
                     NO_FIT)


def test_ctrl_c_to_the_process_group_stops_a_pool_campaign_cleanly(small_campaign, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    folder, _, _ = small_campaign
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robochlam_nodes.cli.main", "campaign", str(folder), "--out",
         str(out), "--jobs", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if list((out / "cache").glob("*.json")):
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: parent and workers
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    # The running tasks finish and are cached, the others are cancelled: a clean stop.
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "campaign interrupted; the finished bags are cached" in err
