# Steady-state cost of `accelcal run` at 1 kHz: a text stream (holds and moves over the 26
# reference directions) into a pty, the release daemon reading it; CPU (utime+stime from
# /proc/PID/stat) and VmRSS (/proc/PID/status) over the run after a 5 s warm-up.
# usage: python3 scripts/measure_daemon.py target/release/accelcal [SECONDS=40] [DIR]
import os, pty, tty, subprocess, time, math, random, sys
d = sys.argv[3] if len(sys.argv) > 3 else "/tmp/accelcal-measure"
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
rate_hz = 1000.0
[output]
file = "params.json"
socket = "events.sock"
[state]
path = "state.json"
''')
log = open(d + "/log", "w")
p = subprocess.Popen([sys.argv[1], "run", "--config", d + "/c.toml"], stderr=log)
time.sleep(0.5)
dirs = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)]
dirs = [tuple(c / math.sqrt(sum(x * x for x in v)) for c in v) for v in dirs]
rnd = random.Random(1)
rate, t0, n = 1000.0, time.monotonic(), 0
def stat():
    f = open(f"/proc/{p.pid}/stat").read().split(")")[1].split()
    ticks = int(f[11]) + int(f[12])
    rss = [l for l in open(f"/proc/{p.pid}/status") if l.startswith("VmRSS")][0].split()[1]
    return ticks, int(rss)
marks = {}
dur = float(sys.argv[2]) if len(sys.argv) > 2 else 40.0
while True:
    el = time.monotonic() - t0
    if el > dur: break
    if 5.0 <= el and "a" not in marks: marks["a"] = (time.monotonic(), stat())
    target = int(el * rate)
    buf = []
    while n < target:
        t = n / rate
        seg = int(t / 3.5); ph = t - seg * 3.5
        dv = dirs[seg % 26]
        if ph < 0.5:  # move
            w = math.sin(math.pi * ph / 0.5)
            dv = (dv[0] + w, dv[1] - w, dv[2] + 0.5 * w)
            nn = math.sqrt(sum(x * x for x in dv)); dv = tuple(x / nn for x in dv)
        raw = [1670 * 9.80665 * dv[i] + (120, -85, 210)[i] + rnd.gauss(0, 4) for i in range(3)]
        buf.append(f"{t:.4f},{raw[0]:.2f},{raw[1]:.2f},{raw[2]:.2f}\n")
        n += 1
    if buf: os.write(m, "".join(buf).encode())
    time.sleep(0.005)
b = (time.monotonic(), stat())
a = marks["a"]
hz = os.sysconf("SC_CLK_TCK")
cpu = (b[1][0] - a[1][0]) / hz / (b[0] - a[0])
print(f"lines written {n}, window {b[0]-a[0]:.1f} s: CPU {100*cpu:.2f} % of a core, VmRSS {a[1][1]} kB -> {b[1][1]} kB")
print("poses in state:", open(d + "/state.json").read().count('"mean"'))
p.terminate(); print("exit", p.wait())
