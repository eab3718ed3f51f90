#!/usr/bin/env bash
# The hardware-GPU check: every GPU figure l0flow needs, from one call on a machine with a GPU
# that can build nothing (no crates registry) and is lent for minutes. Writes one Markdown
# table (gpu_check.md, with the kernel and profile tables below it), the JSON reports of every
# step (gpu_check.json) and the commands' output (gpu_check.log) to $OUT, or to --out DIR.
#
# Steps, each with its own timeout, each skipped with a line in the table when the deadline
# (default 480 s from the start) leaves too little time for it; the outputs are rewritten after
# every step, so a run cut short still leaves its table:
#   the Vulkan loader (unpacked from gpu_carry/gl when the machine has none), the adapter (with
#   VK_DRIVER_FILES pointed at the NVIDIA ICD when none is found), the device's copy bandwidth
#   (PyTorch, where present), `l0flow bench --compare` at 32⁴ and 64⁴, the 64⁴ droplets
#   registration A→B on --backend gpu and on cpu (time, error, separate pieces, peak RSS, GPU
#   memory, the per-kernel profile), B→A on the GPU, the two-way in-between at α = 0.5 on the GPU
#   and on the CPU (and the difference), the GPU registration profiled, and, if time is left,
#   the 128³ × 128 in-between from --grid 64⁴ flows on the GPU.
#
# On the GPU machine (it reaches nothing outside it; the working tree travels, ≤ 64 MiB):
#   here, after each build:  cargo build --release -p l0flow-cli && scripts/gpu_check.sh --prepare
#       fills the ignored folder gpu_carry/ (≈ 25 MiB): the stripped release binary (--bin PATH),
#       its version and the checkout's commit in gpu_carry/COMMIT, the 64³ droplets takes A and B
#       (--data DIR, default the shared mantaflow droplets pair), and the Vulkan loader's
#       Debian packages (apt-get download, amd64), then prints what will travel.
#   there:       run(command="bash scripts/gpu_check.sh", carry=["gpu_carry"], timeout_s=600)
#       (--deadline S for another budget; the binary, data and loader come from gpu_carry/)
#   here, always before a call there:  scripts/gpu_check.sh --quick
#       the same steps on this machine's adapter (lavapipe where there is no GPU) at 16⁴–32⁴:
#       benches at 16⁴ and 32⁴, the registrations and in-betweens on the bundled droplets pair
#       resampled to 16⁴, the "production" in-between at 32³ × 32 from --grid 16⁴ flows,
#       against the bundled half-way take M. Exits non-zero if any step fails or is skipped.
#
# Options: --quick | --prepare | --out DIR | --deadline SECONDS | --bin PATH | --data DIR
#   (A/, B/, optional M/) | --data128 DIR (128³ takes A/, B/, optional M/; default: made from
#   the 64³ takes with `l0flow resample`) | --work DIR (scratch, default /tmp/l0flow-gpu-check)
#   | --bench-sizes N,M (default 32,64) | --allow-software (full mode on a software adapter:
#   a dry run of the full path, e.g. with --data on 16³ takes and --bench-sizes 8,16).
# Exit status: 0 every step that ran passed (--quick: and none was skipped); 1 a step failed or
# timed out; 2 no binary, data or adapter.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

checkout() { # the checkout's commit, and whether the code in it differs from that commit
  echo "checkout at $(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet HEAD -- crates shaders Cargo.toml Cargo.lock || echo ', with uncommitted changes to the code')"
}

prepare() {
  local data=$root/../shared/data/mantaflow/droplets carry=$root/gpu_carry bin=$root/target/release/l0flow
  local from=
  while [ $# -gt 0 ]; do
    case $1 in
      --data) data=$2; shift 2 ;;
      --bin) bin=$2; from="built as $2"; shift 2 ;;
      *) echo "--prepare takes only --data DIR and --bin PATH" >&2; exit 2 ;;
    esac
  done
  [ -x "$bin" ] || { echo "no binary $bin: cargo build --release -p l0flow-cli" >&2; exit 2; }
  cd "$root"
  local exclude; exclude=$(git rev-parse --git-path info/exclude)
  mkdir -p "$(dirname "$exclude")"
  grep -qx '/gpu_carry/' "$exclude" 2>/dev/null || echo '/gpu_carry/' >> "$exclude"
  mkdir -p "$carry/gl"
  strip -o "$carry/l0flow" "$bin" 2>/dev/null || cp "$bin" "$carry/l0flow"
  for v in A B M; do
    if [ -d "$data/$v" ]; then
      chmod -R u+w "$carry/droplets/$v" 2>/dev/null || true; rm -rf "$carry/droplets/$v"
      mkdir -p "$carry/droplets"; cp -R --no-preserve=mode "$data/$v" "$carry/droplets/$v"
    fi
  done
  [ -d "$carry/droplets/A" ] && [ -d "$carry/droplets/B" ] || { echo "no takes A/ and B/ in $data" >&2; exit 2; }
  if ! ls "$carry"/gl/libvulkan1_*.deb >/dev/null 2>&1; then
    # The device notes' recipe: the amd64 packages of the loaders, unpacked there with dpkg -x.
    mkdir -p /tmp/amd64/partial
    local o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64)
    apt-get "${o[@]}" update -qq
    (cd "$carry/gl" && apt-get "${o[@]}" download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
  fi
  echo "$("$carry/l0flow" --version); ${from:-$(checkout)}" > "$carry/COMMIT"
  du -sh "$carry"/* | sed "s|$root/||"
  # What travels: tracked files, untracked files git does not ignore, and the carried folder.
  local tree; tree=$(git ls-files -z -co --exclude-standard | du -cb --files0-from=- 2>/dev/null | tail -1 | cut -f1)
  local carried; carried=$(du -sb "$carry" | cut -f1)
  echo "travels: working tree $((tree / 1048576)) MiB + gpu_carry $((carried / 1048576)) MiB = $(((tree + carried) / 1048576)) MiB (at most 64 MiB)"
  [ $((tree + carried)) -lt $((64 * 1048576)) ] || { echo "too large to travel" >&2; exit 2; }
  echo "binary: $(cat "$carry/COMMIT"); there: run(command=\"bash scripts/gpu_check.sh\", carry=[\"gpu_carry\"], timeout_s=600)"
}

if [ "${1:-}" = --prepare ]; then shift; prepare "$@"; exit 0; fi

exec python3 - "$root" "$@" <<'PY'
import argparse, datetime, glob, json, os, re, shutil, signal, subprocess, sys, threading, time

root = sys.argv[1]
ap = argparse.ArgumentParser(prog="scripts/gpu_check.sh", description="the hardware-GPU check (header of the script)")
ap.add_argument("--quick", action="store_true", help="the same steps here at 16⁴–32⁴")
ap.add_argument("--out", help="output folder (default $OUT, else /tmp/l0flow-gpu-check-out)")
ap.add_argument("--deadline", type=float, help="seconds for the whole run (default 480; --quick 900)")
ap.add_argument("--bin", help="the l0flow binary (default gpu_carry/l0flow, else target/release/l0flow)")
ap.add_argument("--data", help="the 64³ takes: a folder with A/, B/ and optionally M/")
ap.add_argument("--data128", help="the 128³ takes: a folder with A/, B/ and optionally M/")
ap.add_argument("--work", default="/tmp/l0flow-gpu-check", help="scratch folder (emptied first)")
ap.add_argument("--bench-sizes", help="the two bench grids, N,M (default 32,64; --quick 16,32)")
ap.add_argument("--allow-software", action="store_true", help="full mode on a software adapter")
args = ap.parse_args(sys.argv[2:])

T0 = time.monotonic()
quick = args.quick
deadline = args.deadline if args.deadline is not None else (900.0 if quick else 480.0)
RESERVE = 5.0  # seconds kept for the last write of the outputs
carry = os.path.join(root, "gpu_carry")
out = args.out or os.environ.get("OUT") or "/tmp/l0flow-gpu-check-out"
os.makedirs(out, exist_ok=True)
work = args.work
if os.path.isdir(work):
    shutil.rmtree(work)
os.makedirs(work)
os.environ.setdefault("XDG_RUNTIME_DIR", work)  # Mesa's WSI looks for one

def shown(p):
    r = os.path.relpath(p, root)
    return p if r.startswith("..") else r

def first_existing(*paths):
    for p in paths:
        if p and os.path.exists(p):
            return p
    return None

binary = args.bin or first_existing(os.path.join(carry, "l0flow"), os.path.join(root, "target/release/l0flow"))
if quick:
    data = args.data or os.path.join(root, "data/droplets")
else:
    data = args.data or first_existing(os.path.join(carry, "droplets"),
                                       os.path.join(root, "../shared/data/mantaflow/droplets"))
data128 = args.data128 or (None if quick else first_existing(os.path.join(carry, "droplets128")))

def left():
    return deadline - (time.monotonic() - T0)

def stamp():
    return "[%5.0f s]" % (time.monotonic() - T0)

def sup(n):
    return str(n).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))

NVSMI = shutil.which("nvidia-smi")

def gpu_mem_used():
    try:
        r = subprocess.run([NVSMI, "--query-gpu=memory.used", "--format=csv,noheader,nounits"],
                           capture_output=True, text=True, timeout=10)
        return max(float(x) for x in r.stdout.split())
    except Exception:
        return None

class GpuSampler:
    """Peak of nvidia-smi's memory.used above its value before the step (MiB)."""
    def __init__(self):
        self.base = gpu_mem_used() if NVSMI else None
        self.peak = self.base
        self.stop = threading.Event()
        self.t = None
        if self.base is not None:
            self.t = threading.Thread(target=self.loop, daemon=True)
            self.t.start()
    def loop(self):
        while not self.stop.wait(0.25):
            v = gpu_mem_used()
            if v is not None:
                self.peak = max(self.peak, v)
    def done(self):
        if self.t is None:
            return None
        self.stop.set()
        self.t.join()
        return max(0.0, self.peak - self.base)

logf = open(os.path.join(out, "gpu_check.log"), "w")

def log(s):
    logf.write(s + "\n")
    logf.flush()

def tail(path, n=6000):
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - n))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""

def run_cmds(key, cmds, timeout, env=None):
    """Runs cmds one after another in their own process group, within timeout seconds in all.
    Returns (status, wall, peak RSS MiB over them, [stdout paths], [stderr paths], error)."""
    t0 = time.monotonic()
    rss = 0.0
    outs, errs = [], []
    for i, cmd in enumerate(cmds):
        o = os.path.join(work, "%s.%d.out" % (key, i))
        e = os.path.join(work, "%s.%d.err" % (key, i))
        outs.append(o)
        errs.append(e)
        log("$ " + " ".join(cmd))
        try:
            with open(o, "w") as fo, open(e, "w") as fe:
                p = subprocess.Popen(cmd, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL,
                                     start_new_session=True, env=env)
        except OSError as ex:
            return "failed", time.monotonic() - t0, rss, outs, errs, str(ex)
        status = None
        while True:
            pid, st, ru = os.wait4(p.pid, os.WNOHANG)
            if pid == p.pid:
                p.returncode = os.waitstatus_to_exitcode(st)
                rss = max(rss, ru.ru_maxrss / 1024.0)
                break
            if time.monotonic() - t0 > timeout:
                os.killpg(p.pid, signal.SIGKILL)
                pid, st, ru = os.wait4(p.pid, 0)
                p.returncode = -9
                rss = max(rss, ru.ru_maxrss / 1024.0)
                status = "timeout"
                break
            time.sleep(0.05)
        log(tail(o, 3000).rstrip())
        log(tail(e, 6000).rstrip())
        if status == "timeout":
            return status, time.monotonic() - t0, rss, outs, errs, "stopped after %.0f s (its time limit)" % timeout
        if p.returncode != 0:
            return "failed", time.monotonic() - t0, rss, outs, errs, "exit %d: %s" % (
                p.returncode, " ".join(tail(e, 400).split()[-40:]))
    return "ok", time.monotonic() - t0, rss, outs, errs, None

rows = []      # the table
reports = {}   # key -> parsed reports
meta = {"started": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "mode": "quick" if quick else "full", "deadline_s": deadline}
failed = False

def add_row(key, label, backend, grid, status, wall=None, rss=None, gpu=None, result="", optional=False):
    global failed
    if optional and status == "failed":
        status = "n/a"  # a reference measurement this machine cannot make: no failure of l0flow's
    if status in ("failed", "timeout") or (quick and status == "skipped"):
        failed = True
    rows.append({"key": key, "step": label, "backend": backend, "grid": grid, "status": status,
                 "wall_s": wall, "rss_mib": rss, "gpu_mib": gpu, "result": result})
    print("%s %-44s %-8s %s %s" % (stamp(), label, status, "" if wall is None else "%.1f s" % wall, result), flush=True)
    write_outputs()

def step(key, label, backend, grid, cmds, cap, need, parse=None, on_gpu=False, optional=False, partial=False):
    """One table row: skipped when less than `need` seconds are left; at most `cap` seconds."""
    avail = left() - RESERVE
    if avail < need:
        add_row(key, label, backend, grid, "skipped",
                result="%.0f s left of the deadline, needs about %.0f s" % (max(avail, 0), need), optional=optional)
        return None
    sampler = GpuSampler() if on_gpu else None
    status, wall, rss, outs, errs, err = run_cmds(key, cmds, min(cap, avail))
    gpu = sampler.done() if sampler else None
    result = err or ""
    rec = {"status": status, "wall": wall, "outs": outs, "errs": errs}
    if status == "timeout":
        last = [l.strip() for l in tail(errs[-1], 2000).split("\n") if l.strip()]
        if last:
            result += "; last output: " + last[-1]
    if parse is not None and (status == "ok" or (status == "timeout" and partial)):
        try:
            r = parse(rec)
            if r:
                result = r if status == "ok" else "%s; %s" % (err, r)
        except Exception as ex:
            status, result = "failed", "could not read its output: %r" % ex
    add_row(key, label, backend, grid, status, wall, rss, gpu, result, optional)
    return rec if status == "ok" else None

def fmt(v, spec):
    return "–" if v is None else spec % v

def write_outputs():
    md = []
    mode = ("--quick (this machine's adapter, 16⁴–32⁴)" if quick else "full")
    md.append("# l0flow GPU check")
    md.append("")
    md.append("%s; mode %s; deadline %.0f s; took %.0f s.  " % (
        meta.get("started"), mode, deadline, time.monotonic() - T0))
    for k in ("host", "gpu", "adapter", "binary", "checkout", "data"):
        if k in meta:
            md.append("%s: %s.  " % (k, meta[k]))
    md.append("")
    md.append("| step | backend | grid | wall s | peak RSS MiB | GPU MiB | result | status |")
    md.append("|---|---|---|---|---|---|---|---|")
    for r in rows:
        md.append("| %s | %s | %s | %s | %s | %s | %s | %s |" % (
            r["step"], r["backend"], r["grid"], fmt(r["wall_s"], "%.1f"), fmt(r["rss_mib"], "%.0f"),
            fmt(r["gpu_mib"], "%.0f"), r["result"].replace("|", "/"), r["status"]))
    for key in sorted(k for k in reports if re.fullmatch(r"bench\d+", k)):
        b = reports.get(key)
        if not b or len(b.get("tables", [])) < 2:
            continue
        cpu, gpu = b["tables"][0], b["tables"][1]
        dev = meta.get("device_copy_bandwidth")
        md += ["", "## Kernels at %d⁴ (`l0flow bench --compare --size %d`)" % (b["size"], b["size"]), "",
               "CPU: %s; GPU: %s. Host copy bandwidth %.1f GB/s%s." % (
                   cpu["backend"], gpu["backend"], b["copy_bandwidth"] / 1e9,
                   "; device copy bandwidth %.0f GB/s" % (dev / 1e9) if dev else ""), "",
               "| kernel | bytes/cell | CPU ms | GPU ms | GPU GB/s | GPU %% of %s copy | CPU / GPU time |" % ("device" if dev else "host"),
               "|---|---|---|---|---|---|---|"]
        g = {x["kernel"]: x for x in gpu["rows"]}
        for c in cpu["rows"]:
            x = g.get(c["kernel"])
            if x is None:
                continue
            ref = dev or b["copy_bandwidth"]
            md.append("| %s | %g | %.3f | %.3f | %.1f | %.0f %% | %.2f |" % (
                c["kernel"], c["bytes_per_cell"], c["seconds"] * 1e3, x["seconds"] * 1e3,
                x["bytes_per_second"] / 1e9, 100 * x["bytes_per_second"] / ref, c["seconds"] / x["seconds"]))
    pg, pc = reports.get("profile_gpu_kernels"), reports.get("reg_cpu_kernels")
    if pg or pc:
        md += ["", "## Registration profile (`register --profile`, each kernel waited for)", ""]
        if meta.get("device_copy_bandwidth"):
            md.append("Device copy bandwidth %.0f GB/s (the GPU's GB/s below against it).  " % (meta["device_copy_bandwidth"] / 1e9))
        for name, p in (("GPU", pg), ("CPU", pc)):
            if p:
                md.append("%s: %s  " % (name, p["header"]))
        md += ["", "| kernel | GPU calls | GPU s | GPU share | GPU GB/s | CPU calls | CPU s | CPU share | CPU GB/s |",
               "|---|---|---|---|---|---|---|---|---|"]
        names = []
        for p in (pg, pc):
            for k in (p or {}).get("kernels", []):
                if k["kernel"] not in names:
                    names.append(k["kernel"])
        def cells(p, n):
            k = next((k for k in (p or {}).get("kernels", []) if k["kernel"] == n), None)
            if not k:
                return ["–"] * 4
            return [str(k["calls"]), "%.3f" % k["seconds"], "%.1f %%" % k["share"], k["gbs"]]
        for n in names:
            md.append("| %s | %s |" % (n, " | ".join(cells(pg, n) + cells(pc, n))))
    with open(os.path.join(out, "gpu_check.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    with open(os.path.join(out, "gpu_check.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows, "reports": reports}, f, indent=1, default=str)

def sh(cmd, timeout=20):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              shell=isinstance(cmd, str)).stdout.strip()
    except Exception:
        return ""

# --- the machine, the binary, the data --------------------------------------------------
cpu_model = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
mem_gib = next((int(l.split()[1]) / 2**20 for l in open("/proc/meminfo") if l.startswith("MemTotal")), 0)
meta["host"] = "%d cores (%s), %.0f GiB" % (os.cpu_count(), cpu_model, mem_gib)
if NVSMI:
    meta["gpu"] = sh([NVSMI, "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"]) or "nvidia-smi gave nothing"
head = sh("git -C '%s' rev-parse --short HEAD 2>/dev/null" % root)
prepared = None
if binary and os.path.realpath(binary).startswith(os.path.realpath(carry)) and os.path.exists(os.path.join(carry, "COMMIT")):
    prepared = open(os.path.join(carry, "COMMIT")).read().strip()
if head:
    dirty = subprocess.run(["git", "-C", root, "diff", "--quiet", "HEAD", "--", "crates", "shaders", "Cargo.toml", "Cargo.lock"]).returncode
    meta["checkout"] = "%s%s" % (head, ", with uncommitted changes to the code" if dirty else "")
print("%s l0flow GPU check, %s mode, deadline %.0f s, outputs in %s" % (stamp(), meta["mode"], deadline, out), flush=True)

if binary and os.path.isfile(binary) and not os.access(binary, os.X_OK):
    # a carried file may arrive without its executable bit
    shutil.copy(binary, os.path.join(work, "l0flow"))
    os.chmod(os.path.join(work, "l0flow"), 0o755)
    binary = os.path.join(work, "l0flow")
if not binary or not os.access(binary, os.X_OK):
    add_row("binary", "binary", "", "", "failed", result="no l0flow binary (--bin, gpu_carry/l0flow or target/release/l0flow)")
    sys.exit(2)
meta["binary"] = "%s (%s)" % (shown(binary), "prepared: " + prepared if prepared else sh([binary, "--version"]))
L = [binary, "-q"]

def dims_of(path):
    r = subprocess.run(L + ["info", path, "--json"], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip())
    d = json.loads(r.stdout)["dims"]
    return d["x"], d["y"], d["z"], d["t"]

try:
    full_dims = dims_of(os.path.join(data, "A"))
    dims_of(os.path.join(data, "B"))
except Exception as ex:
    add_row("data", "data", "", "", "failed", result="no takes A/ and B/ in %s (--data): %s" % (data, ex))
    sys.exit(2)
has_m = os.path.isdir(os.path.join(data, "M"))
meta["data"] = "%s: %d³ × %d frames%s" % (shown(data), full_dims[0], full_dims[3], ", with M" if has_m else "")

def grid_label(d):
    if d[0] == d[1] == d[2] == d[3]:
        return "%d%s" % (d[0], sup(4))
    if d[0] == d[1] == d[2]:
        return "%d³ × %d" % (d[0], d[3])
    return "%d×%d×%d × %d" % d

def grid_arg(d):
    return "%dx%dx%dx%d" % d

# --- the Vulkan loader and the adapter -------------------------------------------------
def have_loader():
    return "libvulkan.so.1" in sh(["ldconfig", "-p"])

if not quick:
    if have_loader():
        add_row("loader", "Vulkan loader", "", "", "ok", result="libvulkan.so.1 already installed")
    else:
        debs = sorted(glob.glob(os.path.join(carry, "gl", "*.deb")) + glob.glob(os.path.join(root, ".gl", "*.deb")))
        if not debs:
            add_row("loader", "Vulkan loader", "", "", "failed",
                    result="no libvulkan.so.1 and no .deb in gpu_carry/gl (scripts/gpu_check.sh --prepare)")
        else:
            step("loader", "Vulkan loader", "", "", [["dpkg", "-x", d, "/"] for d in debs] + [["ldconfig"]], 60, 0,
                 parse=lambda rec: "unpacked %d packages (%s)%s" % (
                     len(debs), ", ".join(os.path.basename(d).split("_")[0] for d in debs),
                     "" if have_loader() else "; still no libvulkan.so.1"))

ADAPTER_RE = re.compile(r"^gpu \((.*), (DiscreteGpu|IntegratedGpu|VirtualGpu|Other|Cpu), (\w+)")

def probe(env):
    p = os.path.join(work, "probe.json")
    if os.path.exists(p):
        os.remove(p)
    st, wall, rss, outs, errs, err = run_cmds("probe", [L + ["bench", "--size", "8", "--backend", "gpu", "--reps", "1", "--json", p]], 120, env)
    if st != "ok":
        return None, err
    name = json.load(open(p))["tables"][0]["backend"]
    return name, None

t_probe = time.monotonic()
adapter, err = probe(None)
tried = []
def is_hw(a):
    m = ADAPTER_RE.match(a or "")
    return bool(m) and m.group(2) != "Cpu"
if not quick and not is_hw(adapter):
    icds = []
    for pat in ("/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd*.json", "/usr/share/vulkan/icd.d/nvidia_icd*.json",
                "/etc/vulkan/icd.d/nvidia_icd*.json", "/usr/local/nvidia/share/vulkan/icd.d/*.json"):
        icds += [x for x in sorted(glob.glob(pat)) if x not in icds]
    for icd in icds:
        env = dict(os.environ, VK_DRIVER_FILES=icd)
        egl = "/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json"
        if os.path.exists(egl):
            env["__EGL_VENDOR_LIBRARY_FILENAMES"] = egl
        tried.append(icd)
        a, e = probe(env)
        if is_hw(a):
            adapter, err = a, None
            os.environ.update(VK_DRIVER_FILES=icd)
            if "__EGL_VENDOR_LIBRARY_FILENAMES" in env:
                os.environ["__EGL_VENDOR_LIBRARY_FILENAMES"] = env["__EGL_VENDOR_LIBRARY_FILENAMES"]
            break
        err = err or e
note = (" (VK_DRIVER_FILES=%s)" % os.environ["VK_DRIVER_FILES"]) if "VK_DRIVER_FILES" in os.environ else ""
if adapter is None:
    add_row("adapter", "adapter", "gpu", "", "failed", time.monotonic() - t_probe,
            result="no adapter: %s%s" % (err, "; tried " + ", ".join(tried) if tried else ""))
    log(sh("ldconfig -p | grep -i vulkan; ls -l /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/nvidia/share/vulkan/icd.d 2>&1"))
    sys.exit(2)
meta["adapter"] = adapter + note
if not quick and not is_hw(adapter) and not args.allow_software:
    add_row("adapter", "adapter", "gpu", "", "failed", time.monotonic() - t_probe,
            result="only a software adapter: %s%s (--allow-software runs on it)" % (adapter, "; tried " + ", ".join(tried) if tried else ""))
    sys.exit(2)
add_row("adapter", "adapter", "gpu", "", "ok", time.monotonic() - t_probe, result=adapter + note)

# --- the device's copy bandwidth (the GPU's bandwidth share is measured against it) ----------
TORCH = r"""
import time, torch
x = torch.empty(1 << 28, dtype=torch.float32, device="cuda"); y = torch.empty_like(x)
for _ in range(3): y.copy_(x)
torch.cuda.synchronize(); t = time.perf_counter()
for _ in range(20): y.copy_(x)
torch.cuda.synchronize(); dt = (time.perf_counter() - t) / 20
print(2 * x.numel() * 4 / dt); print(torch.cuda.get_device_name(0))
"""
if NVSMI and not quick:
    def p_torch(rec):
        lines = open(rec["outs"][0]).read().split("\n")
        meta["device_copy_bandwidth"] = float(lines[0])
        return "%.0f GB/s read + write (2 × 1 GiB, PyTorch `copy_` on %s)" % (float(lines[0]) / 1e9, lines[1])
    step("devbw", "device copy bandwidth", "cuda", "", [["python3", "-c", TORCH]], 90, 20, p_torch, optional=True)

# --- the kernels -----------------------------------------------------------------------
sizes = [int(x) for x in args.bench_sizes.split(",")] if args.bench_sizes else ((16, 32) if quick else (32, 64))
reps = ["--reps", "1"] if quick else []
def p_bench(key):
    def p(rec):
        b = json.load(open(os.path.join(work, key + ".json")))
        reports[key] = b
        cpu = {x["kernel"]: x for x in b["tables"][0]["rows"]}
        gpu = {x["kernel"]: x for x in b["tables"][1]["rows"]}
        both = [k for k in cpu if k in gpu]
        faster = sum(1 for k in both if gpu[k]["seconds"] < cpu[k]["seconds"])
        pcg = "PCG iteration"
        s = "host copy %.1f GB/s; GPU faster on %d of %d kernels" % (b["copy_bandwidth"] / 1e9, faster, len(both))
        if pcg in both:
            s += "; PCG iteration CPU %.2f ms, GPU %.2f ms (%.2f×)" % (
                cpu[pcg]["seconds"] * 1e3, gpu[pcg]["seconds"] * 1e3, cpu[pcg]["seconds"] / gpu[pcg]["seconds"])
        return s
    return p
for i, n in enumerate(sizes):
    key = "bench%d" % (i + 1)
    step(key, "bench --compare", "cpu + gpu", "%d%s" % (n, sup(4)),
         [L + ["bench", "--size", str(n), "--compare", "--json", os.path.join(work, key + ".json")] + reps],
         240 if n >= 64 else 150, 60 if n >= 64 else 20, p_bench(key), on_gpu=True)

# --- registrations on the shared pair (quick: the bundled pair resampled to 16⁴) ---------
if quick:
    base = (16, 16, 16, 16)
    small = os.path.join(work, "takes16")
    ok = step("takes16", "takes resampled to 16⁴", "cpu", "16⁴",
              [L + ["resample", os.path.join(data, v), "--grid", grid_arg(base), "-o", os.path.join(small, v)]
               for v in ("A", "B", "M") if os.path.isdir(os.path.join(data, v))], 60, 5,
              lambda rec: "the bundled pair%s, `l0flow resample --grid 16x16x16x16`" % (" and M" if has_m else ""))
    reg_data = small if ok else None
else:
    base = full_dims
    reg_data = data
g = grid_label(base)
A, B, M = (os.path.join(reg_data or data, v) for v in ("A", "B", "M"))
has_m_reg = os.path.isdir(M)

def pieces(p):
    c = {k["min_cells"]: k for k in p["classes"]}
    def pct(v):
        return "n/a" if v is None else "%.1f %%" % (100 * v)
    s = "pieces ≥ 8 cells: %s covered" % pct(c[8]["recall"]) if 8 in c else ""
    if 256 in c and c[256]["pieces"]:
        s += ", %.0f %% of the %d ≥ 256 half covered" % (100 * c[256]["half_covered"], c[256]["pieces"])
    return s

def p_register(key, flow):
    def p(rec):
        r = json.load(open(flow[:-4] + ".json"))
        its = [sum(it.get("linear_iters", 0) for it in lv.get("iterations", [])) for lv in r.get("levels", [])]
        small = dict(r)
        for k in ("pieces", "initial_pieces"):
            if k in small:
                small[k] = {kk: vv for kk, vv in small[k].items() if kk != "per_frame"}
        reports[key] = small
        s = "error %.4f → %.6f %%; %s; CG its %s; solve %.1f s" % (
            r["initial_error"], r["final_error"], pieces(r["pieces"]), "/".join(map(str, its)), r["seconds"])
        prof = parse_profile(rec["errs"][-1])
        if prof:
            reports[key + "_kernels"] = prof
            top = sorted(prof["kernels"], key=lambda k: -k["seconds"])[:3]
            s += "; profile: " + ", ".join("%s %.0f %%" % (k["kernel"], k["share"]) for k in top)
        return s
    return p

PROF_ROW = re.compile(r"^(?P<k>\S.*?)\s+(?P<calls>\d+)\s+(?P<s>[\d.]+)\s+(?P<share>[\d.]+)%\s+(?P<gbs>\S+)\s+(?P<pc>\S+)\s*$")
def parse_profile(path):
    lines = open(path, encoding="utf-8", errors="replace").read().split("\n")
    for i, l in enumerate(lines):
        if l.startswith("kernel profile ("):
            ks = []
            for row in lines[i + 2:]:
                m = PROF_ROW.match(row)
                if not m:
                    break
                ks.append({"kernel": m["k"].strip(), "calls": int(m["calls"]), "seconds": float(m["s"]),
                           "share": float(m["share"]), "gbs": m["gbs"], "pct_copy": m["pc"]})
            return {"header": l.strip(), "kernels": ks}
    return None

gpu_reg_s = None
def reg(key, label, src, tgt, flow, backend, extra=(), cap=240, need=30):
    return step(key, label, backend, g, [L[:1] + ["register", src, tgt, "-o", flow, "--backend", backend] + list(extra)],
                cap, need, p_register(key, flow), on_gpu=(backend == "gpu"))

if reg_data:
    fab, fba, fcpu = (os.path.join(work, x) for x in ("a2b_gpu.npz", "b2a_gpu.npz", "a2b_cpu.npz"))
    t = time.monotonic()
    r_ab = reg("reg_gpu", "register A→B", A, B, fab, "gpu", cap=240)
    if r_ab:
        gpu_reg_s = r_ab["wall"]
    reg("reg_cpu", "register A→B, profiled", A, B, fcpu, "cpu", ["--profile"], cap=240)
    need = 1.3 * gpu_reg_s + 5 if gpu_reg_s else 30
    r_ba = reg("reg_gpu_ba", "register B→A", B, A, fba, "gpu", cap=240, need=need) if r_ab else None
    if r_ab is None:
        add_row("reg_gpu_ba", "register B→A", "gpu", g, "skipped", result="A→B on the GPU did not finish")

    # --- the two-way in-between at α = 0.5, GPU and CPU --------------------------------------
    ib_gpu, ib_cpu = os.path.join(work, "ib_gpu"), os.path.join(work, "ib_cpu")
    def vol(path):
        r = json.load(open(os.path.join(path, "interpolate.json")))
        a = r["alphas"][0]
        worst = max(abs(c - t) / t for c, t in zip(a["volume_cells"], a["volume_target"]) if t > 0)
        reports.setdefault("interpolate", {})[os.path.basename(path)] = r
        return len(a["frames"]), worst
    def err_json(path):
        return json.load(open(path))
    if r_ab and r_ba:
        cmds = [L + ["interpolate", A, B, "--flow-ab", fab, "--flow-ba", fba, "--alpha", "0.5", "-o", ib_gpu,
                     "--format", "npy", "--backend", "gpu"]]
        if has_m_reg:
            cmds.append(L + ["error", os.path.join(ib_gpu, "alpha_0.50.npy"), M, "--json"])
        def p_ib(rec):
            n, worst = vol(ib_gpu)
            s = "two-way, α = 0.5, %d frames, volume within %.2f %% of its target" % (n, 100 * worst)
            if has_m_reg:
                e = err_json(rec["outs"][1])
                reports["ib_gpu_vs_m"] = e
                s += "; vs M: error %.4f %%, %s" % (e["error"], pieces(e["pieces"]))
            return s
        need = 20 if quick else 10
        ok_ib = step("ib_gpu", "in-between", "gpu", g, cmds, 180, need, p_ib, on_gpu=True)
        cmds = [L + ["interpolate", A, B, "--flow-ab", fab, "--flow-ba", fba, "--alpha", "0.5", "-o", ib_cpu,
                     "--format", "npy", "--backend", "cpu"]]
        if ok_ib:
            cmds.append(L + ["error", os.path.join(ib_gpu, "alpha_0.50.npy"), os.path.join(ib_cpu, "alpha_0.50.npy"), "--json"])
        def p_ibc(rec):
            n, worst = vol(ib_cpu)
            s = "the GPU's flows, %d frames" % n
            if ok_ib:
                e = err_json(rec["outs"][1])
                reports["ib_gpu_vs_cpu"] = e
                s += "; GPU in-between vs this one: error %.6f %%, %s" % (e["error"], pieces(e["pieces"]))
            return s
        step("ib_cpu", "in-between (same flows)", "cpu", g, cmds, 180, 10, p_ibc)
    else:
        for k, lab, b in (("ib_gpu", "in-between", "gpu"), ("ib_cpu", "in-between (same flows)", "cpu")):
            add_row(k, lab, b, g, "skipped", result="needs both GPU flows")

    # --- the GPU registration profiled (each kernel waited for) ----------------------------
    extra = ["--profile"]
    label = "register A→B, profiled"
    if not r_ab:
        extra += ["--max-residual-iters", "1"]
        label += " (1 residual iteration a level)"
    need = 1.5 * gpu_reg_s + 5 if gpu_reg_s else 30
    reg("profile_gpu", label, A, B, os.path.join(work, "a2b_gpu_profile.npz"), "gpu", extra, cap=240, need=need)
else:
    for k, lab in (("reg_gpu", "register A→B"), ("reg_cpu", "register A→B, profiled"), ("reg_gpu_ba", "register B→A"),
                   ("ib_gpu", "in-between"), ("ib_cpu", "in-between (same flows)"), ("profile_gpu", "register A→B, profiled")):
        add_row(k, lab, "", g, "skipped", result="no takes at %s" % g)

# --- production: the in-between at full resolution from --grid flows ------------------------
# full: 128³ × 128 takes (--data128, else the 64³ takes resampled), flows on a 64⁴ grid;
# quick: the bundled 32³ × 32 takes, flows on a 16⁴ grid.
if quick:
    big, pd, pm = full_dims, data, os.path.join(data, "M")
    pgrid = base
else:
    big = (2 * full_dims[0], 2 * full_dims[1], 2 * full_dims[2], 2 * full_dims[3])
    pd = data128 or os.path.join(work, "takes128")
    pm = os.path.join(pd, "M")
    pgrid = full_dims
G = "%d³ × %d" % (big[0], big[3]) if big[0] == big[1] == big[2] else grid_label(big)
need_reg = 1.3 * gpu_reg_s + 5 if gpu_reg_s else 30
prod_ok = True
if not quick and not data128:
    # about 7 s a take on 2 cores at 128³; the registrations and the in-between need time after it
    if left() - RESERVE < 2 * need_reg + 60:
        add_row("takes_big", "%s takes" % G, "cpu", G, "skipped",
                result="%.0f s left; the %s steps need about %.0f s before their in-between" % (
                    max(left() - RESERVE, 0), G, 2 * need_reg + 60))
        prod_ok = False
    else:
        prod_ok = bool(step("takes_big", "%s takes" % G, "cpu", G,
                            [L + ["resample", os.path.join(data, v), "--grid", grid_arg(big), "-o", os.path.join(pd, v)]
                             for v in ("A", "B")], 180, 20,
                            lambda rec: "the %s takes resampled (`l0flow resample --grid %s`)" % (grid_label(full_dims), grid_arg(big))))
if prod_ok and not gpu_reg_s:
    add_row("prod", "in-between from --grid flows", "gpu", G, "skipped", result="the GPU registration did not finish")
    prod_ok = False
if prod_ok:
    PA, PB = os.path.join(pd, "A"), os.path.join(pd, "B")
    gab, gba = os.path.join(work, "grid_a2b.npz"), os.path.join(work, "grid_b2a.npz")
    gl = "%s from --grid %s" % (G, grid_label(pgrid))
    def p_greg(key, flow):
        def p(rec):
            r = json.load(open(flow[:-4] + ".json"))
            reports[key] = {k: v for k, v in r.items() if k not in ("pieces", "initial_pieces")}
            return "error on the solve grid %.4f → %.6f %%; solve %.1f s" % (r["initial_error"], r["final_error"], r["seconds"])
        return p
    ok1 = step("grid_gpu", "register A→B --grid", "gpu", gl,
               [L + ["register", PA, PB, "--grid", grid_arg(pgrid), "-o", gab, "--backend", "gpu"]], 240, need_reg,
               p_greg("grid_gpu", gab), on_gpu=True)
    ok2 = ok1 and step("grid_gpu_ba", "register B→A --grid", "gpu", gl,
                       [L + ["register", PB, PA, "--grid", grid_arg(pgrid), "-o", gba, "--backend", "gpu"]], 240, need_reg,
                       p_greg("grid_gpu_ba", gba), on_gpu=True)
    if ok2:
        pout = os.path.join(work, "prod_out")
        cmds = [L + ["interpolate", PA, PB, "--flow-ab", gab, "--flow-ba", gba, "--alpha", "0.5", "-o", pout, "--backend", "gpu"]]
        if os.path.isdir(pm):
            cmds.append(L + ["error", os.path.join(pout, "alpha_0.50"), pm, "--json"])
        def p_prod(rec):
            n = len(glob.glob(os.path.join(pout, "alpha_0.50", "data", "*.uni")))
            s = "%d of %d frames written" % (n, big[3])
            if rec["status"] == "ok":
                r = json.load(open(os.path.join(pout, "interpolate.json")))
                reports.setdefault("interpolate", {})["prod"] = r
                if os.path.isdir(pm):
                    e = json.load(open(rec["outs"][1]))
                    reports["prod_vs_m"] = e
                    s += "; vs M: error %.4f %%, %s" % (e["error"], pieces(e["pieces"]))
            return s
        step("prod", "in-between from --grid flows", "gpu", gl, cmds, 600, 30, p_prod, on_gpu=True, partial=True)
    elif ok1:
        add_row("prod", "in-between from --grid flows", "gpu", gl, "skipped", result="needs both --grid flows")

meta["seconds"] = time.monotonic() - T0
write_outputs()
print()
print(open(os.path.join(out, "gpu_check.md")).read().split("\n## ")[0])
count = {}
for r in rows:
    count[r["status"]] = count.get(r["status"], 0) + 1
print("%s done: %s; %s" % (stamp(), ", ".join("%d %s" % (n, s) for s, n in count.items()), os.path.join(out, "gpu_check.md")))
sys.exit(1 if failed else 0)
PY
