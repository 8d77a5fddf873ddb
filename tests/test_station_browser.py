"""The station in a real browser (Debian's chromium, headless, driven by Selenium through
Debian's chromedriver) against a real daemon: `rig run --sim-plant --sim-panel` (the
simulated plant in the daemon's process, its safety controller's panel worked from the
test) and `rig station` as their own processes.

On the bench page: log in, see armed, press Enable and see running, open the E-stop and
see safe with the reason, close it and reset, back to armed; a second browser session (a
viewer) sees the same state and may not enable; the daemon's log names the web user and
the station. On the test page: a plan with one manual step answered by a click, the
browser gone mid-plan, a new page that shows where it is and then its verdict, and the
report. On the history page: the run from the results store.

With RIG_STATION_SCREENSHOTS=FOLDER set, each page's screenshot is written there
(docs/ has them: `make station-screenshots`)."""
import os
import queue
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from rig.logs.reader import read_log
from tests.conftest import ROOT
from tests.test_daemon_process import RELAXED
from tests.test_station import PASSWORDS, ROLES, station_file

webdriver = pytest.importorskip("selenium.webdriver")
pytest.importorskip("starlette")
from selenium.common.exceptions import (  # noqa: E402
    NoSuchElementException,
    StaleElementReferenceException,
    TimeoutException,
    WebDriverException,
)
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

pytestmark = pytest.mark.real_clock       # a daemon on a real clock: run alone (Makefile)
RIG = [sys.executable, "-m", "rig.cli"]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
if not (CHROMIUM and DRIVER):
    pytest.skip("no chromium and chromedriver (.ci/run installs Debian's chromium and "
                "chromium-driver)", allow_module_level=True)
WAIT_S = 60                               # a loaded machine: the page's 4 Hz, far inside it
SHOTS = os.environ.get("RIG_STATION_SCREENSHOTS")
ACCOUNTS = []                             # the running bench's account, for a failure


def browser():
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
              "--no-first-run", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
              "--window-size=1400,1000"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})   # for a failure's account
    return webdriver.Chrome(options=o, service=Service(DRIVER))


def shot(driver, name):
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(Path(SHOTS) / f"station-{name}.png"))


class Bench:
    """The daemon against the simulated plant, its panel, and the station before it."""

    def __init__(self, folder):
        from rig.station.users import add_user
        self.folder = folder
        self._threads = {}
        self.file = station_file(folder)
        # the test's plan: one manual step, long enough to be mid-plan when the browser goes
        plan = folder / "station_check.toml"
        plan.write_text(plan.read_text().replace("duration_s = 0.4", "duration_s = 30.0"))
        for name, pw in PASSWORDS.items():
            add_user(folder / "users.toml", name, ROLES[name], pw)
        self.lines = {}
        try:
            self._start(folder)
        except BaseException:
            self.close()                      # no daemon of an hour left behind a failure
            raise
        ACCOUNTS.append(self.account)

    def _start(self, folder):
        self.daemon = subprocess.Popen(
            RIG + ["run", "--sim-plant", "--sim-panel", "--log-dir", str(folder / "daemon"),
                   "--scenario", "closed_centre_ehps/at_rest", "--set",
                   "scenario.duration_s=3600", *RELAXED], cwd=ROOT, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        # every pipe read to its end by a thread of its own: a full pipe would stop its
        # writer mid-run, and what each wrote is a failure's account
        up = self._first_line("daemon")                  # its log and socket: it is up
        assert up.startswith("rig run: log "), self.account()
        self.station = subprocess.Popen(
            RIG + ["station", "--station-file", str(self.file), "--port", "0"], cwd=folder,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        line = self._first_line("station")
        assert "http://127.0.0.1:" in line, self.account()
        self.url = line.split()[3].rstrip("/")

    def _first_line(self, name):
        """The process's first line on stdout (its pipes drained from now on); "" if it
        ended or wrote none within WAIT_S, its stderr then read to the end where it ended."""
        proc = getattr(self, name)
        out = self._drain(f"{name} stdout", proc.stdout)
        self._drain(f"{name} stderr", proc.stderr)
        try:
            line = out.get(timeout=WAIT_S)
        except queue.Empty:
            return ""
        if not line:                                     # its stdout ended: so did it
            self._threads[f"{name} stderr"].join(timeout=WAIT_S)
        return line

    def _drain(self, name, stream):
        """A thread that reads the stream's lines into self.lines[name]; a queue of them as
        they come."""
        got, kept = queue.Queue(), self.lines.setdefault(name, [])

        def read():
            for line in stream:
                kept.append(line)
                got.put(line)
            got.put("")                                  # the end: no first line waits on
        thread = threading.Thread(target=read, name=name, daemon=True)
        thread.start()
        self._threads[name] = thread
        return got

    def account(self):
        """Whether each process lives, and the last lines each wrote."""
        out = []
        for name in ("daemon", "station"):
            proc = getattr(self, name, None)
            if proc is not None:
                code = proc.poll()
                out.append(f"{name}: {'running' if code is None else f'exited {code}'}")
        for name, kept in self.lines.items():
            out += [f"{name}: {line.rstrip()}" for line in kept[-15:]]
        return "\n".join(out)

    def output(self, name):
        return "".join(self.lines.get(name, []))

    def panel(self, line):
        self.daemon.stdin.write(line + "\n")
        self.daemon.stdin.flush()

    def _ended(self, name):
        proc = getattr(self, name, None)
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()                         # one that ignores SIGTERM is not left behind
            proc.wait(timeout=60)
        for stream in ("stdout", "stderr"):     # the pipes of an ended process end too
            thread = self._threads.get(f"{name} {stream}")
            if thread is not None:
                thread.join(timeout=60)

    def stop_daemon(self):
        self._ended("daemon")
        return self.output("daemon stdout"), self.output("daemon stderr")

    def close(self):
        if getattr(self, "daemon", None) is not None:
            self.daemon.stdin.close()
        try:
            self._ended("station")
        finally:
            self._ended("daemon")
        self.station_out = self.output("station stdout"), self.output("station stderr")
        if self.account in ACCOUNTS:            # the last test closes it before the fixture
            ACCOUNTS.remove(self.account)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    b = Bench(tmp_path_factory.mktemp("station"))
    yield b
    b.close()


def log_in(driver, url, name):
    driver.get(url + "/login")
    driver.find_element(By.ID, "user").send_keys(name)
    driver.find_element(By.ID, "password").send_keys(PASSWORDS[name], Keys.ENTER)
    until(driver, lambda d: d.current_url.endswith("/bench"))


def state_of(driver):
    return driver.find_element(By.CSS_SELECTOR, ".bench .state").text


def seen(driver):
    """What the page shows and its console said: a timed-out wait's account."""
    out = [f"url {driver.current_url}"]
    for css in (".bench .state", ".bench .why", ".reply", "#link"):
        try:
            e = driver.find_element(By.CSS_SELECTOR, css)
            out.append(f"{css}: {e.text!r} class={e.get_attribute('class')!r}")
        except WebDriverException as exc:
            out.append(f"{css}: {type(exc).__name__}")
    try:
        out += [f"console: {m['level']} {m['message']}" for m in driver.get_log("browser")]
    except WebDriverException as exc:
        out.append(f"console: {type(exc).__name__}")
    return "\n".join(out + [account() for account in ACCOUNTS])


def until(driver, what, timeout_s=WAIT_S):
    """what(driver) once it is true: an element the page re-drew meanwhile is read again.
    On a time-out the page's state, reply, link and console are in the failure."""
    try:
        return WebDriverWait(driver, timeout_s, poll_frequency=0.1,
                             ignored_exceptions=(StaleElementReferenceException,
                                                 NoSuchElementException)).until(what)
    except TimeoutException:
        raise AssertionError(f"not within {timeout_s} s; the page:\n{seen(driver)}") from None


def test_the_bench_page_enable_e_stop_and_reset_seen_by_two_sessions(bench):
    a, b = browser(), browser()
    try:
        a.get(bench.url + "/bench")
        assert a.current_url.endswith("/login")          # no page without a session
        shot(a, "login")
        log_in(a, bench.url, "ana")
        until(a, lambda d: state_of(d) == "ARMED")
        lamps = {li.get_attribute("data-input"): li.get_attribute("class")
                 for li in a.find_elements(By.CSS_SELECTOR, ".lamps li")}
        assert lamps == {"estop": "closed", "enable": "closed", "door_closed": "closed"}
        until(a, lambda d: len(d.find_elements(By.CSS_SELECTOR, ".plot canvas")) >= 4)
        a.find_element(By.CSS_SELECTOR, "button[data-word=enable]").click()
        until(a, lambda d: state_of(d) == "RUNNING")
        assert a.find_element(By.CSS_SELECTOR, ".reply").text == "enable: done"
        shot(a, "bench")
        # a second session, a viewer: the same state, and no Enable for it
        log_in(b, bench.url, "vic")
        until(b, lambda d: state_of(d) == "RUNNING")
        assert not b.find_element(By.CSS_SELECTOR, "button[data-word=enable]").is_enabled()
        # the E-stop opens on the bench's safety controller (the plant's frame)
        bench.panel("estop open")
        for d in (a, b):
            until(d, lambda d: state_of(d) == "SAFE")
            assert "latched:" in d.find_element(By.CSS_SELECTOR, ".bench .why").text
            assert "E-stop" in d.find_element(By.CSS_SELECTOR, ".bench .why").text \
                or "estop" in d.find_element(By.CSS_SELECTOR, ".bench .why").text
        until(a, lambda d: "open" in d.find_element(By.CSS_SELECTOR,
                                                    "li[data-input=estop]").get_attribute("class"))
        shot(a, "bench-safe")
        # a reset while the cause is there is refused, and the page says why
        a.find_element(By.CSS_SELECTOR, "button[data-word=reset]").click()
        until(a, lambda d: "reset: refused" in d.find_element(By.CSS_SELECTOR, ".reply").text)
        assert state_of(a) == "SAFE"
        bench.panel("estop close")
        until(a, lambda d: "closed" in d.find_element(
            By.CSS_SELECTOR, "li[data-input=estop]").get_attribute("class"))
        a.find_element(By.CSS_SELECTOR, "button[data-word=reset]").click()
        for d in (a, b):
            until(d, lambda d: state_of(d) == "ARMED")
    finally:
        a.quit()
        b.quit()
    out, err = bench.stop_daemon()
    # the daemon's event log names the web user and the station beside the station's peer
    log = read_log(sorted((bench.folder / "daemon").glob("rig-*.mcap"))[0])
    ops = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "operator"]
    assert any(d.startswith("enable by ") and d.endswith(" for ana at station hil-test: done")
               for d in ops), ops
    assert any(d.startswith("reset by ") and " for ana at station hil-test: " in d
               for d in ops), ops


def test_a_plan_from_the_test_page_survives_its_browser_and_shows_its_verdict(bench):
    a = browser()
    try:
        log_in(a, bench.url, "ana")
        a.get(bench.url + "/test")
        until(a, lambda d: d.find_elements(By.CSS_SELECTOR, "#plan option"))
        assert [o.text for o in a.find_elements(By.CSS_SELECTOR, "#plan option")] == [
            "station_check.toml", "closed_centre_ehps/conformity"]
        # a scanner types the serial and Enter
        a.find_element(By.ID, "dut").send_keys("SN-7001", Keys.ENTER)
        until(a, lambda d: d.find_element(By.ID, "prompt").is_displayed())
        assert a.find_element(By.ID, "prompt-text").text == \
            "Check that every hose is tight, then press Done"
        shot(a, "test-prompt")
        a.find_element(By.ID, "prompt-done").click()
        until(a, lambda d: "running" in d.find_element(By.CSS_SELECTOR,
                                                       "li[data-step='0'] .badge").text.lower())
    finally:
        a.quit()                              # the browser goes away mid-plan
    b = browser()
    try:
        log_in(b, bench.url, "ana")
        b.get(bench.url + "/test")
        # the new page shows where the plan is, then its end
        until(b, lambda d: d.find_element(By.ID, "run-card").is_displayed())
        assert "SN-7001" in b.find_element(By.ID, "run-title").text
        # while it runs: no form for the next unit, and Abort at hand
        assert not b.find_element(By.ID, "start-card").is_displayed()
        assert b.find_element(By.ID, "abort").is_displayed()
        until(b, lambda d: d.find_element(By.ID, "verdict").is_displayed(), timeout_s=180)
        assert b.find_element(By.ID, "verdict").text.startswith("PASS")
        assert not b.find_element(By.ID, "abort").is_displayed()
        # the run over: the form again, its serial field ready for the scanner
        until(b, lambda d: d.find_element(By.ID, "start-card").is_displayed())
        assert b.switch_to.active_element.get_attribute("id") == "dut"
        until(b, lambda d: [r.find_elements(By.TAG_NAME, "td")[-1].text for r in
                            d.find_elements(By.CSS_SELECTOR, "#measures tr")] == ["PASS", "PASS"])
        shot(b, "test-verdict")
        link = b.find_element(By.ID, "report-link").get_attribute("href")
        b.get(link)
        assert "SN-7001" in b.page_source and "station check" in b.page_source
        b.get(bench.url + "/history")
        first = until(b, lambda d: [r.text for r in d.find_elements(By.CSS_SELECTOR,
                                                                   "#runs tr")][:1])[0]
        assert "SN-7001" in first and "PASS" in first
        until(b, lambda d: d.find_elements(By.CSS_SELECTOR, "#trend-plot canvas"))
        shot(b, "history")
    finally:
        b.quit()


def test_no_password_reaches_the_station_s_lines(bench):
    bench.close()
    out, err = bench.station_out
    assert "ana (operator) logged in" in err
    for pw in PASSWORDS.values():
        assert pw not in out + err
