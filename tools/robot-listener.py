#!/usr/bin/env python3
"""A stand-in robot controller: listens on a TCP port and prints every action line that
gestured forwards (serve --action-endpoint HOST:PORT).

    python3 tools/robot-listener.py 127.0.0.1:9000
"""
import socket
import sys
import threading
from datetime import datetime

def serve(conn, peer):
    with conn, conn.makefile("r", encoding="utf-8", errors="replace") as lines:
        for line in lines:
            print(f"{datetime.now():%H:%M:%S.%f} {peer[0]}:{peer[1]} -> {line.rstrip()}", flush=True)

def main():
    host, _, port = (sys.argv[1] if len(sys.argv) > 1 else "127.0.0.1:9000").rpartition(":")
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
