#!/usr/bin/env python3
"""Drives `handoff serve` with Physical Intelligence's own client (`openpi-client`'s
WebsocketClientPolicy, msgpack + websockets), as a robot script written for OpenPI would.

Optional, run by hand (the cargo tests do not need Python):

    python -m venv /tmp/venv && /tmp/venv/bin/pip install openpi-client
    cargo build -p handoff_cli
    /tmp/venv/bin/python scripts/serve_openpi_client.py --policy runs/bc [--handoff target/debug/handoff]

Checks, over loopback only: the metadata; actions equal to TrainedPolicy's for the image that
`handoff serve --check` uses (read from its output), with the grasp state tracked by the server,
sent as a numpy scalar, and sent as a one-element array; a wrong API key refused with HTTP 401;
every bad message (float image, wrong shape, NaN grasp state, missing key, malformed msgpack,
text frame, oversize) answered by an error text frame and a close on its own connection while
another connection keeps being served; SIGTERM stops the server cleanly.
"""
import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

import msgpack
import numpy as np
import websockets.sync.client
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy

RESULTS = {"passed": 0, "failed": 0}


def check(name, condition, detail=None):
    condition = bool(condition)
    RESULTS["passed" if condition else "failed"] += 1
    print(("ok   " if condition else "FAIL ") + name + ("" if condition or detail is None else f": {detail!r}"))


def pattern(height, width):
    """The image of `handoff serve --check` (handoff_serve/src/check.rs)."""
    y, x = np.indices((height, width))
    return np.stack([x * 7 % 256, y * 5 % 256, (x + y) * 3 % 256], axis=-1).astype(np.uint8)


def expected_actions(handoff, policy):
    """TrainedPolicy's actions for the pattern, by grasp state, from `handoff serve --check`."""
    out = subprocess.run(
        [handoff, "serve", "--policy", policy, "--check", "--port", "0"],
        check=True, capture_output=True, text=True,
    ).stdout
    found = re.findall(r"grasp state ([+-]1): action \[([^\]]*)\] equals TrainedPolicy's", out)
    return {int(g): np.array([np.float32(v) for v in a.split(",")], dtype=np.float32) for g, a in found}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(port, seconds=60):
    deadline = time.time() + seconds
    while time.time() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1) as r:
                return r.status == 200 and r.read() == b"OK\n"
        except OSError:
            time.sleep(0.2)
    return False


def refused(uri, key, payload):
    """Sends one bad message on a new connection: (error text, close code)."""
    headers = {"Authorization": f"Api-Key {key}"}
    with websockets.sync.client.connect(uri, max_size=None, additional_headers=headers) as ws:
        ws.recv()  # metadata
        ws.send(payload)
        text = ws.recv()
        try:
            ws.recv()
        except websockets.ConnectionClosed as closed:
            return text, closed.rcvd.code if closed.rcvd else None
    return text, None


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="a BC run folder")
    parser.add_argument("--handoff", default="target/debug/handoff")
    args = parser.parse_args()

    expected = expected_actions(args.handoff, args.policy)
    check("handoff serve --check gives TrainedPolicy's actions", set(expected) == {1, -1}, expected)
    port, key = free_port(), "openpi-test-key"
    with tempfile.TemporaryDirectory() as tmp:
        key_file = os.path.join(tmp, "key")
        with open(key_file, "w") as f:
            f.write(key + "\n")
        server = subprocess.Popen(
            [args.handoff, "serve", "--policy", args.policy, "--port", str(port),
             "--api-key-file", key_file, "--max-message-mib", "1"],
            stderr=subprocess.PIPE, text=True,
        )
        try:
            run_checks(port, key, expected)
        finally:
            server.send_signal(signal.SIGTERM)
            _, err = server.communicate(timeout=30)
        check("SIGTERM stops the server with status 0", server.returncode == 0, err)
        check("the server reports what it served", "stopped:" in err, err)
    print(f"{RESULTS['passed']} passed, {RESULTS['failed']} failed")
    return 1 if RESULTS["failed"] else 0


def run_checks(port, key, expected):
    check("GET /healthz answers OK", wait_healthy(port))
    policy = WebsocketClientPolicy(host="127.0.0.1", port=port, api_key=key)
    meta = policy.get_server_metadata()
    check("metadata names the action space and rate",
          meta["server"] == "handoff" and meta["action_horizon"] == 1 and meta["control_rate_hz"] > 0, meta)
    h, w = meta["image_size"]
    image = pattern(h, w)
    reply = policy.infer({"observation/wrist_image": image})
    actions = reply["actions"]
    check("actions are a float32 [1, dim] array", actions.dtype == np.float32 and actions.shape == (1, len(meta["action_names"])), actions)
    check("actions equal TrainedPolicy's (grasp state tracked by the server)", np.array_equal(actions[0], expected[1]), (actions, expected[1]))
    check("server_timing is there", {"infer_ms", "queue_ms", "batch_size"} <= set(reply["server_timing"]), reply)
    for name, grasp in [("numpy scalar", np.float32(-1.0)), ("1-element array", np.array([-1.0]))]:
        reply = policy.infer({"observation/wrist_image": image, "observation/grasp_state": grasp})
        check(f"grasp state as a {name}: actions equal TrainedPolicy's", np.array_equal(reply["actions"][0], expected[-1]), reply["actions"])
    big = policy.infer({"observation/wrist_image": pattern(2 * h, 2 * w + 40)})["actions"][0]
    check("an image of another size is answered", big.shape == actions[0].shape and np.all(np.abs(big) <= 1))
    check("the gripper is binarized", all(abs(a[-1]) == 1.0 for a in [actions[0], big]))

    uri = f"ws://127.0.0.1:{port}"
    try:
        WebsocketClientPolicy(host="127.0.0.1", port=port, api_key="wrong")
        check("a wrong API key is refused", False, "admitted")
    except websockets.InvalidStatus as e:
        check("a wrong API key is refused with HTTP 401", e.response.status_code == 401, e)

    pack = msgpack_numpy.packb
    bad = {
        "float image": (pack({"observation/wrist_image": image.astype(np.float32)}), "not |u1", 1007),
        "wrong shape": (pack({"observation/wrist_image": image[:, :, 0]}), "not [height, width, 3]", 1007),
        "NaN grasp state": (pack({"observation/wrist_image": image, "observation/grasp_state": np.float64("nan")}), "not within", 1007),
        "missing key": (pack({"observation/image": image}), "observation/image", 1007),
        "malformed msgpack": (b"\x81\xa5x", "not valid msgpack", 1007),
        "text frame": ("{}", "binary msgpack", 1003),
        "oversize": (pack({"observation/wrist_image": pattern(700, 700)}), "too large", 1009),
    }
    for name, (payload, text, code) in bad.items():
        got_text, got_code = refused(uri, key, payload)
        check(f"{name}: error text and close {code}", isinstance(got_text, str) and text in got_text and got_code == code, (got_text, got_code))
        again = policy.infer({"observation/wrist_image": image, "observation/grasp_state": np.float32(1.0)})
        check(f"  ... the other connection is still served", np.array_equal(again["actions"][0], expected[1]))


if __name__ == "__main__":
    sys.exit(main())
