#!/usr/bin/env python3
"""A sensor's collector and labeller in one, with Python's standard library only: connects to
gestured serve, declares a device, streams takes from CSV files (the data-set layout: a
header t_ms,<channel names>, then one row per reading), and answers the server's queries
from the keyboard.

    python3 tools/sensor-client.py --device phone take1.csv take2.csv
    python3 tools/sensor-client.py --answer wave take.csv   # answers every query "wave"

At the prompt: a name answers the newest query (a known gesture corrects, an unknown one
is taught as new), "y" confirms its guess, "q7 NAME" answers query q7, "s" skips it; an
empty line or end of input streams the next file.
"""
import argparse
import csv
import json
import os
import queue
import socket
import sys
import threading
import time


class Connection:
    """One line-protocol connection: requests with ids, pushes and replies read on a thread."""

    def __init__(self, address, token):
        host, _, port = address.rpartition(":")
        self.sock = socket.create_connection((host or "127.0.0.1", int(port)), timeout=10)
        self.sock.settimeout(None)
        self.lines = self.sock.makefile("r", encoding="utf-8")
        self.token = token
        self.replies = {}
        self.replied = threading.Condition()
        self.pushes = queue.Queue()
        self.next_id = 0
        server = json.loads(self.lines.readline())
        if server.get("type") != "hello":
            raise SystemExit(f"not a gestured server: {server}")
        self.channels = server["channels"]
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.lines:
            message = json.loads(line)
            if "re" in message and message["re"] is not None:
                with self.replied:
                    self.replies[message["re"]] = message
                    self.replied.notify_all()
            elif message.get("type") == "error":
                print(f"server: {message['code']}: {message['message']}", file=sys.stderr, flush=True)
            else:
                self.pushes.put(message)
        self.pushes.put(None)

    def send(self, request):
        self.sock.sendall((json.dumps(request) + "\n").encode())

    def call(self, request, timeout=10.0):
        """Sends a request and waits for its reply."""
        self.next_id += 1
        rid = f"py{self.next_id}"
        self.send(dict(request, id=rid))
        with self.replied:
            if not self.replied.wait_for(lambda: rid in self.replies, timeout):
                raise SystemExit(f"no reply to {request['type']} within {timeout} s")
            return self.replies.pop(rid)


def read_take(path):
    """A data-set CSV: its channel names and its (t_ms, values) rows."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][0].strip() != "t_ms":
        raise SystemExit(f"{path}: the first row must be the header t_ms,<channel names>")
    names = [n.strip() for n in rows[0][1:]]
    readings = [(float(r[0]), [float(x) for x in r[1:]]) for r in rows[1:] if r]
    return names, readings


def stream_take(conn, stream, readings, seq, t0, pace):
    """Sends a take as one gesture: start, its readings in batches, end. Returns the last
    seq and time."""
    conn.send({"type": "start", "stream": stream, "seq": seq})
    start = time.monotonic()
    t = t0
    for i in range(0, len(readings), 50):
        items = []
        for t_ms, values in readings[i:i + 50]:
            seq += 1
            t = t0 + t_ms
            items.append({"seq": seq, "t_ms": t, "values": values})
        if pace:
            # At the take's own speed, as the sensor would send it.
            wait = (items[-1]["t_ms"] - t0) / 1e3 - (time.monotonic() - start)
            if wait > 0:
                time.sleep(wait)
        conn.send({"type": "readings", "stream": stream, "items": items})
    conn.send({"type": "end", "stream": stream, "seq": seq})
    return seq, t


def describe(push):
    kind = push["type"]
    if kind == "classified":
        v = "no V (fewer than two gestures)" if push["v"] is None else f"V {push['v']:.2f}"
        return f"{push['stream']}: {push['decision']} {push.get('gesture') or '(no guess)'}, {v}"
    if kind == "query":
        names = ", ".join(c["gesture"] for c in push.get("candidates", [])) or "none"
        return f"{push['qid']} asks ({push['reason']}): best {push.get('best') or 'none'}; candidates {names}"
    if kind == "learned":
        return f"learned {push['gesture']}: {push['examples']} example(s)"
    return None


def answer(conn, query, text, known):
    """Answers `query` with what the user typed: y, a name, or s."""
    if text == "s":
        return
    if text == "y":
        if not query.get("best"):
            print("  no guess to confirm; type a name")
            return
        reply = conn.call({"type": "confirm", "qid": query["qid"]})
    elif text in known:
        reply = conn.call({"type": "correct", "qid": query["qid"], "label": text})
    else:
        reply = conn.call({"type": "new", "qid": query["qid"], "label": text})
    if reply["type"] == "error":
        print(f"  refused: {reply['code']}: {reply['message']}")


def handle_pushes(conn, open_queries, known, auto_label, wait_s):
    """Prints what arrives within `wait_s`; answers queries with `auto_label` if given."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            push = conn.pushes.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return
        if push is None:
            raise SystemExit("the server closed the connection")
        line = describe(push)
        if line:
            print(line, flush=True)
        if push["type"] == "learned":
            known.add(push["gesture"])
        if push["type"] == "query":
            open_queries[push["qid"]] = push
            if auto_label:
                answer(conn, push, auto_label, known)
                open_queries.pop(push["qid"], None)


def prompt(conn, open_queries, known):
    """Answers open queries from the keyboard until an empty line or end of input."""
    while open_queries:
        newest = list(open_queries)[-1]
        try:
            text = input(f"[{', '.join(open_queries)}] answer {newest} (name, y, s, qN NAME; empty: go on)> ").strip()
        except EOFError:
            return
        if not text:
            return
        qid, _, rest = text.partition(" ")
        if qid in open_queries and rest:
            answer(conn, open_queries.pop(qid), rest.strip(), known)
        else:
            answer(conn, open_queries.pop(newest), text, known)
        handle_pushes(conn, open_queries, known, None, 0.3)


def main():
    first, rest = __doc__.split("\n\n", 1)
    parser = argparse.ArgumentParser(description=first, epilog=rest, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("takes", nargs="+", help="CSV files in the data-set layout, streamed one after another")
    parser.add_argument("--server", default="127.0.0.1:7878", help="HOST:PORT of gestured serve")
    parser.add_argument("--token", default=os.environ.get("GESTURED_TOKEN"), help="the server's token (default: $GESTURED_TOKEN)")
    parser.add_argument("--device", default="csv", help="the device's name, declared in the hello")
    parser.add_argument("--stream", default="sensor-1", help="the stream's name")
    parser.add_argument("--rate", type=float, help="the device's nominal readings per second")
    parser.add_argument("--fast", action="store_true", help="send each take at once rather than at its own speed")
    parser.add_argument("--answer", metavar="NAME", help="answer every query with NAME, without asking")
    args = parser.parse_args()
    if ":" not in args.server or not args.server.rpartition(":")[2].isdigit():
        parser.error(f"--server {args.server!r} is not HOST:PORT")

    takes = [read_take(p) for p in args.takes]
    names = takes[0][0]
    for path, (other, _) in zip(args.takes, takes):
        if other != names:
            parser.error(f"{path} has other channels than {args.takes[0]}")
    conn = Connection(args.server, args.token)
    device = {"name": args.device, "channels": names}
    if args.rate:
        device["rate_hz"] = args.rate
    hello = {"type": "hello", "proto": 1, "role": "collector", "name": args.stream,
             "session": os.urandom(8).hex(), "device": device}
    if args.token:
        hello["token"] = args.token
    reply = conn.call(hello)
    if reply["type"] == "error":
        raise SystemExit(f"the server refused the device: {reply['code']}: {reply['message']}")
    known = set()
    listing = conn.call({"type": "list", "limit": 100})
    known.update(g["name"] for g in listing.get("gestures", []))
    print(f"connected: device {args.device!r} with {len(names)} channels; {len(known)} gesture(s) known", flush=True)

    open_queries = {}
    seq, t = 0, 0.0
    for path, (_, readings) in zip(args.takes, takes):
        print(f"streaming {path} ({len(readings)} readings)", flush=True)
        seq, t = stream_take(conn, args.stream, readings, seq, t + 1000.0, not args.fast)
        handle_pushes(conn, open_queries, known, args.answer, 1.0)
        if not args.answer and sys.stdin.isatty():
            prompt(conn, open_queries, known)
    handle_pushes(conn, open_queries, known, args.answer, 1.0)
    if not args.answer and not sys.stdin.isatty():
        prompt(conn, open_queries, known)


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        pass
