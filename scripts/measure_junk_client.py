# The daemon's CPU while a client streams junk into its event socket: an idle pty (a device
# plugged in and still), the daemon reading it, and one client writing 64 KiB chunks into the
# Unix socket as fast as it can. MODE `none`: no such client (the baseline); `once`: one
# connection, written until the daemon closes it; `reconnect`: a new connection each time the
# daemon closes one. CPU is utime+stime of the daemon from /proc/PID/stat over SECONDS after
# a 1 s warm-up.
# usage: python3 scripts/measure_junk_client.py target/release/accelcal [SECONDS=10] [MODE=once] [DIR]
import os, pty, tty, subprocess, socket, threading, time, sys

binary = sys.argv[1]
dur = float(sys.argv[2]) if len(sys.argv) > 2 else 10.0
mode = sys.argv[3] if len(sys.argv) > 3 else "once"
d = sys.argv[4] if len(sys.argv) > 4 else "/tmp/accelcal-junk"
assert mode in ("none", "once", "reconnect"), mode
os.makedirs(d, exist_ok=True)
for f in ("state.json", "params.json", "events.sock", "tty"):
    try: os.remove(os.path.join(d, f))
    except FileNotFoundError: pass
m, s = pty.openpty(); tty.setraw(s); os.set_inheritable(m, False); os.set_inheritable(s, False)
os.symlink(os.ttyname(s), d + "/tty")
open(d + "/c.toml", "w").write('''[input]
port = "tty"
format = "text"
columns = "t,x,y,z"
[output]
file = "params.json"
socket = "events.sock"
[state]
path = "state.json"
''')
log = open(d + "/log", "w")
p = subprocess.Popen([binary, "run", "--config", d + "/c.toml"], stderr=log)
sock = d + "/events.sock"
for _ in range(500):
    try:
        c = socket.socket(socket.AF_UNIX); c.connect(sock); c.close(); break
    except OSError:
        time.sleep(0.01)

def ticks():
    f = open(f"/proc/{p.pid}/stat").read().split(")")[1].split()
    return int(f[11]) + int(f[12])

stop = False
sent = {"connections": 0, "bytes": 0, "closed": 0}
def junk():
    chunk = b"x" * 65536
    while not stop:
        c = socket.socket(socket.AF_UNIX)
        c.connect(sock)
        sent["connections"] += 1
        try:
            while not stop:
                sent["bytes"] += c.send(chunk)
        except OSError:
            sent["closed"] += 1
        c.close()
        if mode == "once":
            return
t = threading.Thread(target=junk, daemon=True)
if mode != "none":
    t.start()
time.sleep(1.0)
t0, k0 = time.monotonic(), ticks()
time.sleep(dur)
t1, k1 = time.monotonic(), ticks()
stop = True
hz = os.sysconf("SC_CLK_TCK")
cpu = (k1 - k0) / hz / (t1 - t0)
p.terminate(); p.wait(10)
print(f"mode {mode}: daemon CPU {100 * cpu:.1f} % of one core over {t1 - t0:.1f} s; "
      f"junk client: {sent['connections']} connection(s), {sent['bytes']} bytes sent, "
      f"{sent['closed']} closed by the daemon")
