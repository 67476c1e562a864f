#!/usr/bin/env python3
"""The chaos test's dashboard client: talks to the teleop gateway's HTTP API
on the published port exactly as the page does (session cookie, Origin
header), so the test sees what an operator sees. Standard library only.

  dash.py login USER PASSWORD_ENV      log in, keep the cookie in $DASH_JAR
  dash.py state                        one JSON line: robot shown? audit counters
  dash.py wait-robot TIMEOUT_S         until the dashboard shows fresh telemetry
  dash.py command LABEL SENT_FILE      take control, send a harmless set_mode,
                                       release; append what was sent to SENT_FILE
  dash.py release                      give control back (after a fault cut a command short)
  dash.py verify SENT_FILE             every command the gateway accepted (202)
                                       has exactly one audit row; exit 1 if not
  dash.py account CHECK_JSON           the whole trail: `ward audit check --acks`
                                       (CHECK_JSON, with .before/.after: the
                                       gateway's state around it) against the
                                       published count and the robot's acks

Environment: DASH_URL (http://127.0.0.1:18080), DASH_JAR (cookie file),
DASH_CA (the CA to check an https DASH_URL's certificate against).
"""
import http.cookiejar
import json
import os
import sys
import time
import ssl
import urllib.error
import urllib.request

URL = os.environ.get("DASH_URL", "http://127.0.0.1:18080")
JAR = os.environ.get("DASH_JAR", "/tmp/ward-chaos-cookies.txt")
# The CA the dashboard's certificate is checked against (HTTPS).
CA = os.environ.get("DASH_CA")
# A request to a paused gateway hangs: give up after this and say so.
TIMEOUT_S = float(os.environ.get("DASH_TIMEOUT_S", "5"))


def opener():
    jar = http.cookiejar.MozillaCookieJar(JAR)
    if os.path.exists(JAR):
        jar.load(ignore_discard=True, ignore_expires=True)
    handlers = [urllib.request.HTTPCookieProcessor(jar)]
    if CA:
        # HTTPS checked against the hospital CA only.
        handlers.append(urllib.request.HTTPSHandler(context=ssl.create_default_context(cafile=CA)))
    return jar, urllib.request.build_opener(*handlers)


def call(method, path, body=None):
    """(status, parsed JSON or text); status None when the gateway did not answer."""
    jar, op = opener()
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(URL + path, data=data, method=method)
    req.add_header("Origin", URL)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with op.open(req, timeout=TIMEOUT_S) as r:
            status, raw = r.status, r.read()
    except urllib.error.HTTPError as e:
        status, raw = e.code, e.read()
    except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as e:
        return None, str(e)
    jar.save(ignore_discard=True, ignore_expires=True)
    try:
        return status, json.loads(raw)
    except ValueError:
        return status, raw.decode(errors="replace")


def state():
    st, s = call("GET", "/api/v1/state")
    if st != 200:
        return {"ok": False, "status": st, "error": s}
    tel = s.get("telemetry") or {}
    pose = tel.get("pose") or {}
    return {
        "ok": True,
        "robot_shown": tel != {},
        "telemetry_received_ago_s": s.get("telemetry_received_ago_s"),
        "x_m": pose.get("x_m"),
        "y_m": pose.get("y_m"),
        "mode": tel.get("mode"),
        "counts": s.get("counts"),
        "audit": s.get("audit"),
    }


def tls_check():
    """The dashboard's HTTPS: HSTS on an answer, the session cookie Secure,
    and plain HTTP on the same port gets no dashboard."""
    ctx = ssl.create_default_context(cafile=CA) if CA else None
    out = {}
    try:
        with urllib.request.urlopen(URL + "/healthz", timeout=TIMEOUT_S, context=ctx) as r:
            out["status"] = r.status
            out["hsts"] = r.headers.get("Strict-Transport-Security")
    except (urllib.error.URLError, OSError) as e:
        out["error"] = str(e)
    jar = http.cookiejar.MozillaCookieJar(JAR)
    if os.path.exists(JAR):
        jar.load(ignore_discard=True, ignore_expires=True)
    out["secure_cookie"] = any(c.name == "ward_session" and c.secure for c in jar)
    plain = "http://" + URL.split("://", 1)[-1] + "/healthz"
    try:
        with urllib.request.urlopen(plain, timeout=TIMEOUT_S) as r:
            out["plain_http"] = r.status
    except Exception as e:  # a TLS port answers plain text with garbage or nothing
        out["plain_http"] = "refused: " + type(e).__name__
    ok = out.get("hsts") and out["secure_cookie"] and str(out["plain_http"]).startswith("refused")
    print(json.dumps(out))
    return 0 if ok else 1


def main(argv):
    cmd = argv[1] if len(argv) > 1 else ""
    if cmd == "tls":
        return tls_check()
    if cmd == "login":
        if os.path.exists(JAR):
            os.remove(JAR)
        st, r = call("POST", "/api/v1/login",
                     {"username": argv[2], "password": os.environ[argv[3]]})
        print(json.dumps({"status": st, "reply": r}))
        return 0 if st == 200 else 1
    if cmd == "state":
        s = state()
        print(json.dumps(s))
        return 0 if s["ok"] else 1
    if cmd == "wait-robot":
        t0 = time.monotonic()
        deadline = t0 + float(argv[2])
        last = None
        while time.monotonic() < deadline:
            last = state()
            ago = last.get("telemetry_received_ago_s")
            if last["ok"] and last["robot_shown"] and ago is not None and ago < 2.0:
                last["elapsed_s"] = round(time.monotonic() - t0, 2)
                print(json.dumps(last))
                return 0
            time.sleep(0.25)
        print(json.dumps({"ok": False, "elapsed_s": round(time.monotonic() - t0, 2), "last": last}))
        return 1
    if cmd == "command":
        label, sent_file = argv[2], argv[3]
        out = {"label": label, "wall_unix_s": time.time()}
        st, r = call("POST", "/api/v1/control/take")
        out["take"] = st
        if st == 200:
            # The robot's current mode, so the command changes nothing on the ward.
            mode = state().get("mode") or "assisted"
            st, r = call("POST", "/api/v1/cmd/mode", {"mode": mode})
            out["status"] = st
            if st == 202:
                out.update(seq=r["seq"], issued_at_s=r["issued_at_s"], key=r["key"])
            else:
                out["error"] = r
            out["release"] = call("POST", "/api/v1/control/release")[0]
        else:
            out["error"] = r
        with open(sent_file, "a") as f:
            f.write(json.dumps(out) + "\n")
        print(json.dumps(out))
        return 0
    if cmd == "release":
        st, r = call("POST", "/api/v1/control/release")
        print(json.dumps({"status": st, "reply": r}))
        return 0 if st == 200 else 1
    if cmd == "verify":
        sent = [json.loads(l) for l in open(argv[2]) if l.strip()]
        st, rows = call("GET", "/api/v1/audit?user=chaos&limit=10000")
        if st != 200:
            print(json.dumps({"ok": False, "status": st, "error": rows}))
            return 1
        accepted = [s for s in sent if "seq" in s]
        missing, doubled, applied, delays = [], [], 0, []
        for s in accepted:
            mine = [r for r in rows if r.get("kind") == "command" and r.get("key") == s["key"]
                    and r.get("seq") == s["seq"] and r.get("sent_at_s") == s["issued_at_s"]]
            if not mine:
                missing.append(s["label"])
            elif len(mine) > 1:
                doubled.append(s["label"])
            elif mine[0].get("applied_at_s") is not None:
                applied += 1
                delays.append(round(mine[0]["delay_s"], 2))
        # Rows of commands the test never heard back about (a paused gateway
        # answers after its client gave up): recorded, and counted here.
        known = {(s["seq"], s["issued_at_s"]) for s in accepted}
        extra = [r["seq"] for r in rows if r.get("kind") == "command"
                 and (r.get("seq"), r.get("sent_at_s")) not in known]
        res = {"ok": not missing and not doubled, "tried": len(sent), "accepted": len(accepted),
               "rows_missing": missing, "rows_doubled": doubled, "applied": applied,
               "applied_delays_s": delays, "rows_without_reply": len(extra)}
        print(json.dumps(res))
        return 0 if res["ok"] else 1
    if cmd == "account":
        return account(argv[2])
    print(__doc__, file=sys.stderr)
    return 2


def published(s):
    c = (s or {}).get("counts") or {}
    return c.get("script_sent", 0) + c.get("human_sent", 0)


def account(check_file):
    """Sequence-number accounting of the audit trail, end to end.

    The gateway numbers each key's commands 0, 1, 2, ...; `ward audit check`
    (run against the database between two reads of the gateway's counters)
    says which numbers have records (a person's command its own row, the
    scripted operator's a window row), in every gateway run (the gateway is killed
    once), and which of the commands the robot acknowledged (seen by the ward
    node's monitor) have none. Complete means: every stream starts at 0 with
    no gap and no double; this run's rows lie between the published counts
    read before and after; every ack that reached the gateway filled a row,
    none found no row, nothing failed to be written or waited too long; and
    every command the robot acknowledged, in any run, has its row.
    """
    before, after = json.load(open(check_file + ".before")), json.load(open(check_file + ".after"))
    chk = json.load(open(check_file))
    run = (after.get("audit") or {}).get("run")
    mine = [s for s in chk["streams"] if s["run"] == run]
    rows = sum(s["rows"] for s in mine)
    acked = sum(s["acked"] for s in mine)
    a = after.get("audit") or {}
    problems = []
    if not run:
        problems.append("the gateway did not say its run")
    if not mine:
        problems.append(f"no audit rows of run {run}")
    # The scripted operator's open window may cover up to its declared end.
    open_max = sum(s.get("open_max", 0) for s in mine)
    if not (published(before) <= rows + open_max and rows <= published(after)):
        problems.append(f"{rows} commands recorded (+ up to {open_max} in an open window), "
                        f"but the gateway published {published(before)} … {published(after)}")
    if a.get("failures", 0) or (before.get("audit") or {}).get("failures", 0):
        problems.append(f"{a.get('failures')} audit events not written")
    if a.get("durable_timeouts", 0):
        problems.append(f"{a['durable_timeouts']} commands sent before their row was committed")
    if a.get("acks_unmatched", 0):
        problems.append(f"{a['acks_unmatched']} robot acks found no row")
    # Acks keep arriving while the check runs: the filled rows lie between the two
    # reads. This run's gateway also fills an earlier run's rows (acks of commands
    # the killed gateway sent arrive after the restart): each of its matches filled
    # one row of some run, and every row of this run was filled by this run.
    acked_all = sum(s["acked"] for s in chk["streams"])
    # The scripted operator's acks are written as one summary per window, within
    # a minute: those still pending are matched but not yet in the trail.
    matched_before = ((before.get("audit") or {}).get("acks_matched", 0)
                      - (before.get("audit") or {}).get("acks_pending", 0))
    if not (matched_before <= acked_all and acked <= a.get("acks_matched", 0)):
        problems.append(f"{acked} rows of this run ({acked_all} of all runs) filled by acks, "
                        f"gateway matched {matched_before} … {a.get('acks_matched')}")
    # `missing` counts from 0, so a stream that does not start at 0 shows here too.
    for s in chk["streams"]:
        if not (s["missing"] == 0 and s["duplicates"] == 0):
            problems.append(f"run {s['run']} {s['key']}: {s['missing']} missing (first "
                            f"{s['missing_seqs']}), {s['duplicates']} doubled")
    lost = chk.get("acks_without_row")
    if lost is None:
        problems.append("the robot's acks were not matched against the trail")
    elif lost:
        problems.append(f"{len(lost)} commands the robot acknowledged have no audit row: {lost[:10]}")
    if not chk.get("acks_checked"):
        problems.append("the robot acknowledged no command of the teleop gateway (cannot account end to end)")
    res = {"ok": not problems, "run": run, "streams": mine, "rows": rows, "open_max": open_max,
           "published_before": published(before), "published_after": published(after),
           "rows_acked": acked, "acks_matched": a.get("acks_matched"),
           "acks_unmatched": a.get("acks_unmatched"), "failures": a.get("failures"),
           "runs": len({s["run"] for s in chk["streams"]}),
           "acks_checked": chk.get("acks_checked"), "acks_without_row": len(lost or []),
           "problems": problems}
    print(json.dumps(res))
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
