"""A real `mlflow server` (the package's CLI, sqlite backend, its own artifact root) on 127.0.0.1:
a two-job joblib sweep logs to it over HTTP (`tracking=server`), the REST API holds the parent, the
children, their params, metrics and artifacts, and headless Chromium finds them in the rendered UI.

Alone: `make test-ui` (it installs Debian's chromium and chromium-driver first where they are missing).
The screenshot lands in `test-artifacts/mlflow-ui.png`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.parse
import urllib.request

import pytest

from conftest import ROOT, mlflow_server

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
SCREENSHOT = ROOT / "test-artifacts" / "mlflow-ui.png"


def rest(url: str, path: str, body: dict | None = None, **query) -> dict:
    """One call to the server's REST API (GET with `query`, POST with `body`)."""
    full = f"{url}/api/2.0/mlflow/{path}" + (f"?{urllib.parse.urlencode(query)}" if query else "")
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(full, data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """`mlflow server` on a free loopback port, serving its artifacts from its own root; its URL."""
    with mlflow_server(tmp_path_factory.mktemp("server")) as (url, _):
        yield url


@pytest.fixture(scope="module")
def sweep(server, tmp_path_factory):
    """A two-job joblib sweep against the server, through `tracking=server` and MLFLOW_TRACKING_URI;
    the experiment, its parent and its children as the REST API returns them."""
    cwd = tmp_path_factory.mktemp("sweep")
    env = {k: v for k, v in os.environ.items() if not k.startswith("STYLESHOT_")}
    env |= {"MLFLOW_TRACKING_URI": server, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONWARNINGS": "ignore"}
    out = subprocess.run([sys.executable, "-m", "styleshot.run", "stage=pretrain", "profile=smoke", "tracking=server",
                          "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "threads=1", "-m", "seed=1,2"],
                         cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert not (cwd / "mlruns").exists(), "the sweep wrote a local store instead of the server's"
    exp = rest(server, "experiments/get-by-name", experiment_name="styleshot-hopper")["experiment"]
    runs = rest(server, "runs/search", {"experiment_ids": [exp["experiment_id"]], "max_results": 100})["runs"]
    tags = lambda run: {t["key"]: t["value"] for t in run["data"].get("tags", [])}
    (parent,) = [r for r in runs if tags(r).get("styleshot.sweep") == "true"]
    children = [r for r in runs if tags(r).get("mlflow.parentRunId") == parent["info"]["run_id"]]
    return exp, parent, children


@pytest.mark.long
def test_a_joblib_sweep_logs_to_a_real_server(server, sweep):
    exp, parent, children = sweep
    assert parent["info"]["status"] == "FINISHED"
    assert len(children) == 2 and {c["info"]["status"] for c in children} == {"FINISHED"}
    params = [{p["key"]: p["value"] for p in c["data"]["params"]} for c in children]
    assert sorted(p["seed"] for p in params) == ["1", "2"] and {p["profile.name"] for p in params} == {"smoke"}
    for child in children:
        metrics = {m["key"]: m["value"] for m in child["data"]["metrics"]}
        assert {"eval/return", "train/loss_qvalue", "train/fps"} <= set(metrics), sorted(metrics)
        history = rest(server, "metrics/get-history", run_id=child["info"]["run_id"], metric_key="train/fps")["metrics"]
        assert len(history) >= 2 and len({m["step"] for m in history}) == len(history)
        listed = rest(server, "artifacts/list", run_id=child["info"]["run_id"])["files"]
        sizes = {f["path"]: int(f.get("file_size", 0)) for f in listed if not f["is_dir"]}
        assert sizes.get("policy.pt", 0) > 1000 and sizes.get("checkpoint.pt", 0) > 1000, listed
        # the server holds the bytes: its artifact proxy returns the same policy file the run logged
        uri = f"{server}/get-artifact?" + urllib.parse.urlencode({"path": "policy.pt", "run_uuid": child["info"]["run_id"]})
        with urllib.request.urlopen(uri, timeout=30) as response:
            assert len(response.read()) == sizes["policy.pt"]


@pytest.mark.long
def test_the_mlflow_ui_shows_the_sweep_in_a_real_browser(server, sweep):
    """Headless Chromium renders the experiment's run list: the parent's row, and, expanded, its children's."""
    assert os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER), \
        "Debian's chromium and chromium-driver are not installed: run `make ui-deps` (or `make test-ui`)"
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    exp, parent, children = sweep
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1600,1000"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        driver.get(f"{server}/#/experiments/{exp['experiment_id']}/runs")
        wait = WebDriverWait(driver, 90, poll_frequency=0.5)
        body = lambda d: d.find_element(By.TAG_NAME, "body").text
        wait.until(lambda d: parent["info"]["run_name"] in body(d))
        child_names = [c["info"]["run_name"] for c in children]
        if not all(name in body(driver) for name in child_names):  # nested runs start collapsed: expand the parent
            row = driver.find_element(By.XPATH, f"//*[text()='{parent['info']['run_name']}']/ancestor::*[@role='row'][1]")
            row.find_element(By.XPATH, ".//button").click()
        wait.until(lambda d: all(name in body(d) for name in child_names))
        SCREENSHOT.parent.mkdir(exist_ok=True)
        driver.save_screenshot(str(SCREENSHOT))
    finally:
        driver.quit()
    assert SCREENSHOT.stat().st_size > 10_000
