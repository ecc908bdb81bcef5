"""The dask dashboard of a sweep (the ``dashboard`` extra: ``pip install 'drumsweep[dashboard]'``).

.ci/run installs the extra and runs this file after the main suite, which skips it.
"""

from __future__ import annotations

import urllib.request

import pytest
from output_helpers import sweep_spec

pytest.importorskip("bokeh", reason="the dashboard extra is not installed")

from distributed import Client, LocalCluster

from drumsweep.orchestrator.cluster import dashboard_link
from drumsweep.orchestrator.driver import sweep


def test_a_sweep_prints_the_address_of_a_dashboard_that_answers(tmp_path, capfd):
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      host="127.0.0.1", worker_dashboard_address="127.0.0.1:0",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        link = dashboard_link(client)
        # loopback only: nothing here connects elsewhere
        assert link.startswith("http://127.0.0.1:") and link.endswith("/status")
        with urllib.request.urlopen(link, timeout=60) as page:
            assert page.status == 200 and b"Dask" in page.read()
        sweep(sweep_spec(), tmp_path / "s.nc", client=client, progress=True).close()
    assert f"dask dashboard: {link}" in capfd.readouterr().err
