#!/usr/bin/env python3
"""A stand-in robot controller: listens on a TCP port and prints every action line that
gestured forwards (serve --action-endpoint HOST:PORT).

    python3 tools/robot-listener.py 127.0.0.1:9000
"""
import argparse
import socket
import threading
from datetime import datetime

def serve(conn, peer):
    with conn, conn.makefile("r", encoding="utf-8", errors="replace") as lines:
        for line in lines:
            print(f"{datetime.now():%H:%M:%S.%f} {peer[0]}:{peer[1]} -> {line.rstrip()}", flush=True)

def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] + " " + __doc__.splitlines()[1])
    parser.add_argument("address", nargs="?", default="127.0.0.1:9000", help="HOST:PORT to listen on (default 127.0.0.1:9000)")
    address = parser.parse_args().address
    host, _, port = address.rpartition(":")
    if not port.isdigit():
        parser.error(f"{address!r} is not HOST:PORT")
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host or "127.0.0.1", int(port)))
    s.listen()
    print(f"robot listening on {host or '127.0.0.1'}:{port}", flush=True)
    while True:
        conn, peer = s.accept()
        threading.Thread(target=serve, args=(conn, peer), daemon=True).start()

if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        pass
