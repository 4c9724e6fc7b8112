#!/usr/bin/env python3
"""End-to-end tests of the rold binary, one case per ctest test.

  cli_test.py --rold BIN --work DIR [--version V] CASE     run one case (exit 0 = pass)
  cli_test.py --list                                        print the case names

Shard sets are made by `rold synth`; corruptions are made here, outside the project, and
located with the independent decoder (tfrecord_decode.py), never with rold. Every check
states what was expected and what came out.
"""
import json
import os
import re
import shutil
import struct
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import tfrecord_decode as td  # noqa: E402
import harness  # noqa: E402
from harness import Failure, case, check  # noqa: E402

DEMO_EPISODES = 12
SUBSETS = ("demo_drawer", "demo_pick_place", "demo_push")  # demo's subsets, verify's order


class Ctx:
    def __init__(self, rold, work, version, name):
        self.rold, self.version = rold, version
        self.work = os.path.join(work, name)
        self.pristine = os.path.join(work, "pristine")
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)

    def run(self, *args, rc=None):
        return harness.run_rold(self.rold, *args, rc=rc)

    def fresh_set(self, name="set"):
        """A copy of the pristine demo set (made once by the cli.fixture test, or here)."""
        if not os.path.exists(os.path.join(self.pristine, "shards", "manifest.json")):
            make_pristine(self.rold, self.pristine)
        dst = os.path.join(self.work, name)
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(self.pristine, dst)
        return os.path.join(dst, "shards")


def make_pristine(rold, where):
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    p = subprocess.run([rold, "synth", "-o", tmp, "--episodes", str(DEMO_EPISODES)], capture_output=True, text=True,
                       timeout=120)
    check(p.returncode == 0, f"rold synth exited {p.returncode}: {p.stderr}")
    shutil.rmtree(where, ignore_errors=True)
    os.replace(tmp, where)


# ---- helpers working on the files directly --------------------------------------------------

def shard(root, subset):
    return f"{subset}/shard-00000.tfrecord"


def index_of(root, subset):
    return f"{subset}/shard-00000.index"


def records(root, rel):
    """[(offset, payload length)] of a shard, by the independent decoder."""
    with open(os.path.join(root, rel), "rb") as f:
        data = f.read()
    return [(o, len(p)) for o, p, _ in td.split_records(data, rel)]


def flip_bit(path, offset, bit=0):
    with open(path, "r+b") as f:
        f.seek(offset)
        b = f.read(1)[0]
        f.seek(offset)
        f.write(bytes([b ^ (1 << bit)]))


def truncate(path, size):
    with open(path, "r+b") as f:
        f.truncate(size)


def load_manifest(root):
    with open(os.path.join(root, "manifest.json"), "rb") as f:
        return json.loads(f.read().decode("utf-8"))


def save_manifest(root, m, reseal):
    if reseal:
        m["manifest_crc32c"] = td.manifest_seal(m)
    with open(os.path.join(root, "manifest.json"), "w", encoding="utf-8") as f:
        json.dump(m, f, indent=2, ensure_ascii=False)


PROBLEM = re.compile(r"^rold verify: ([a-z_]+): (.+?)(?:: offset (\d+))?: (.*)$")


def problems_of(stderr):
    """[(kind, file, offset or None, message)] from verify's stderr, summary line excluded."""
    out = []
    for line in stderr.splitlines():
        if re.match(r"^rold verify: \d+ problems? found", line):
            continue
        m = PROBLEM.match(line)
        check(m is not None, f"verify printed a line that is not a problem: {line!r}")
        out.append((m.group(1), m.group(2), int(m.group(3)) if m.group(3) else None, m.group(4)))
    return out


def expect_verify(ctx, root, kind, rel, offset=None, no_offset=False):
    """`rold verify root` must exit 2 naming exactly this first problem."""
    p = ctx.run("verify", root, rc=2)
    probs = problems_of(p.stderr)
    check(len(probs) == 1, f"expected one problem (verify stops at the first), got {probs}")
    got = probs[0]
    want_file = f"{root}/{rel}"
    check(got[0] == kind, f"kind {got[0]!r}, expected {kind!r}: {p.stderr.strip()}")
    check(got[1] == want_file, f"file {got[1]!r}, expected {want_file!r}")
    if offset is not None:
        check(got[2] == offset, f"offset {got[2]}, expected {offset}: {p.stderr.strip()}")
    if no_offset:
        check(got[2] is None, f"offset {got[2]} for a problem about a whole file")
    check(re.search(r"1 problem found", p.stderr), "no '1 problem found' summary line")
    return got


# ---- basics -----------------------------------------------------------------------------------

@case
def version(ctx):
    p = ctx.run("--version", rc=0)
    check(p.stdout.strip() == f"rold {ctx.version}", f"--version printed {p.stdout!r}, expected 'rold {ctx.version}'")


@case
def help_root(ctx):
    p = ctx.run("--help", rc=0)
    for word in ("demo", "inspect", "verify", "bench", "Exit codes", "--version"):
        check(word in p.stdout, f"`rold --help` does not mention {word!r}")


@case
def help_commands(ctx):
    wanted = {("demo",): ["--output", "--force"],
              ("synth",): ["--output", "--episodes", "--force"],
              ("inspect",): ["--episode", "--json", "--subset", "--preview"],
              ("verify",): ["--all", "--quiet"],
              ("bench",): ["shards"],
              ("bench", "shards"): ["--size-mib", "--runs"]}
    for cmd, flags in wanted.items():
        p = ctx.run(*cmd, "--help", rc=0)
        check(p.stdout.strip() != "", f"`rold {' '.join(cmd)} --help` printed nothing")
        for flag in flags:
            check(flag in p.stdout, f"`rold {' '.join(cmd)} --help` does not mention {flag}")


@case
def usage_errors(ctx):
    root = ctx.fresh_set()
    for args in ([], ["nosuch"], ["verify"], ["inspect"], ["verify", root, "--nosuch"], ["verify", root, "extra"],
                 ["inspect", root, "--episode", "-3"], ["inspect", root, "--episode", "x"],
                 ["synth", "--episodes", "0"], ["synth", "--episodes", "many"], ["demo", "--steps", "0"], ["bench", "shards", "--runs", "0"],
                 ["--nosuch"]):
        p = ctx.run(*args)
        check(p.returncode == 1, f"`rold {' '.join(args)}` exited {p.returncode}, expected 1 (usage)\n{p.stderr}")
        check(p.stderr.strip() != "" or p.stdout.strip() != "", f"`rold {' '.join(args)}` said nothing")


@case
def missing_inputs(ctx):
    nowhere = os.path.join(ctx.work, "nowhere")
    p = ctx.run("inspect", nowhere, rc=3)  # documented: 3 = missing file
    check("manifest.json" in p.stderr or nowhere in p.stderr, f"inspect of a missing set: {p.stderr!r}")
    p = ctx.run("verify", nowhere, rc=2)
    probs = problems_of(p.stderr)
    check(probs and probs[0][0] == "missing_file" and probs[0][1] == f"{nowhere}/manifest.json",
          f"verify of a missing set: {probs}")
    root = ctx.fresh_set()
    p = ctx.run("inspect", root, "--episode", str(DEMO_EPISODES))
    check(p.returncode in (2, 3), f"inspect --episode past the end exited {p.returncode}")
    check(f"no episode {DEMO_EPISODES}" in p.stderr, f"inspect --episode past the end: {p.stderr!r}")
    p = ctx.run("synth", "-o", os.path.dirname(root), "--episodes", "2")
    check(p.returncode != 0, "synth over an existing set without --force succeeded")


# ---- a sound set ------------------------------------------------------------------------------

@case
def demo_verify_decode(ctx):
    out = os.path.join(ctx.work, "demo")
    p = ctx.run("synth", "-o", out, "--episodes", "7", rc=0)
    root = os.path.join(out, "shards")
    check(os.path.exists(os.path.join(root, "manifest.json")), f"demo wrote no manifest: {p.stdout}")
    p = ctx.run("verify", root, rc=0)
    check(re.match(r"^ok: 3 shards, 7 episodes", p.stdout), f"verify said {p.stdout!r}")
    check(p.stderr == "", f"verify of a sound set wrote to stderr: {p.stderr!r}")
    p = ctx.run("verify", root, "-q", rc=0)
    check(p.stdout == "", f"verify -q printed {p.stdout!r}")
    p = ctx.run("verify", root, "--all", rc=0)
    summary, probs = td.decode_set(root, synthetic=True)
    check(probs == [], f"the independent decoder finds problems in a fresh demo set: {[str(x) for x in probs]}")
    check(sum(s["episodes"] for s in summary["subsets"].values()) == 7, f"decoder summary {summary}")
    m = load_manifest(root)
    j = json.loads(ctx.run("inspect", root, "--json", rc=0).stdout)
    check(sorted(j["subsets"]) == sorted(m["subsets"]) == list(SUBSETS), f"inspect --json subsets {sorted(j['subsets'])}")
    for name, s in summary["subsets"].items():
        for key in ("episodes", "steps", "bytes", "shards"):
            check(j["subsets"][name][key] == s[key], f"inspect --json {name}.{key} = {j['subsets'][name][key]}, "
                                                    f"decoder counts {s[key]}")
        check(j["subsets"][name]["schema"] == m["subsets"][name]["schema"], f"inspect --json schema of {name}")
    p = ctx.run("inspect", root, rc=0)
    check(all(s in p.stdout for s in SUBSETS) and "total" in p.stdout, f"inspect said {p.stdout!r}")
    # The decoder's own command line on the same set.
    d = subprocess.run([sys.executable, td.__file__, root, "--synthetic"], capture_output=True, text=True)
    check(d.returncode == 0 and "7 records decoded, 0 problems" in d.stdout, f"decoder: {d.stdout[-500:]} {d.stderr}")


def close(a, b):
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def check_summary(name, got, values, shape, preview):
    check(got["shape"] == shape, f"{name}: shape {got['shape']}, decoder has {shape}")
    check(got["first"] == [float(v) for v in values[:preview]], f"{name}: first {got['first']}, decoder {values[:preview]}")
    check(close(got["min"], min(values)) and close(got["max"], max(values)),
          f"{name}: min/max {got['min']}/{got['max']}, decoder {min(values)}/{max(values)}")
    check(close(got["mean"], sum(values) / len(values)), f"{name}: mean {got['mean']}, decoder {sum(values) / len(values)}")


@case
def inspect_episode_matches_decoder(ctx):
    root = ctx.fresh_set()
    found = {}
    td.decode_set(root, on_record=lambda subset, k, f, o, ex: found.__setitem__((subset, k), ex))
    order = [(s, k) for s in SUBSETS for k in range(DEMO_EPISODES // 3)]
    check(len(found) == DEMO_EPISODES and sorted(found) == sorted(order), f"decoder found {sorted(found)}")
    runs = [(g, None, 8) for g in (0, 3, 5, DEMO_EPISODES - 1)] + [(2, "demo_push", 3), (0, "demo_drawer", 0)]
    for k, subset, preview in runs:
        args = ["inspect", root, "--episode", str(k), "--preview", str(preview)] + (["--subset", subset] if subset else [])
        j = json.loads(ctx.run(*args, rc=0).stdout)
        want_loc = (subset, k) if subset else order[k]
        check((j["location"]["subset"], j["location"]["episode_in_subset"]) == want_loc,
              f"{args}: location {j['location']}, expected {want_loc}")
        ex = found[want_loc]
        T = ex["episode_metadata/num_steps"][1][0]
        md = j["episode_metadata"]
        for key in ("subset", "source_file", "embodiment"):
            check(md[key] == ex[f"episode_metadata/{key}"][1][0].decode(), f"{args}: {key} {md[key]!r}")
        for key in ("source_episode_index", "num_steps"):
            check(md[key] == ex[f"episode_metadata/{key}"][1][0], f"{args}: {key} {md[key]}")
        st = j["steps"]
        A = len(ex["steps/action"][1]) // T
        check_summary("action", st["action"], ex["steps/action"][1], [T, A], preview)
        check_summary("action_mask", st["action_mask"], ex["steps/action_mask"][1], [T, A], preview)
        S = len(ex["steps/observation/state"][1]) // T
        check_summary("state", st["observation/state"], ex["steps/observation/state"][1], [T, S], preview)
        check_summary("reward", st["reward"], ex["steps/reward"][1], [T], preview)
        E = len(ex["steps/language_embedding"][1]) // T
        check_summary("language_embedding", st["language_embedding"], ex["steps/language_embedding"][1], [T, E], preview)
        texts = {}
        for t in ex["steps/language_instruction"][1]:
            texts[t.decode()] = texts.get(t.decode(), 0) + 1
        check({x["text"]: x["steps"] for x in st["language_instruction"]} == texts,
              f"language_instruction {st['language_instruction']}, decoder {texts}")
        views = sorted({key.split("/")[2] for key in ex if key.startswith("steps/observation/") and key.count("/") == 3})
        check(views == ["image", "wrist_image"], f"decoder views {views}")
        shown = sorted(key for key in st if key.startswith("observation/") and key != "observation/state")
        check(shown == sorted(f"observation/{v}/{leaf}" for v in views for leaf in ("feature", "jpeg")),
              f"inspect shows {shown}")
        for v in views:
            imgs = ex[f"steps/observation/{v}/jpeg"][1]
            got = st[f"observation/{v}/jpeg"]
            want = {"dtype": "jpeg", "count": len(imgs), "bytes_min": min(map(len, imgs)),
                    "bytes_max": max(map(len, imgs)), "bytes_total": sum(map(len, imgs))}
            check(got == want, f"{v}/jpeg: inspect {got}, decoder {want}")
            check(all(i[:3] == b"\xff\xd8\xff" for i in imgs), f"{v}/jpeg: not JPEG data")
            blobs = ex[f"steps/observation/{v}/feature"][1]
            halves = [x for b in blobs for x in struct.unpack(f"<{len(b) // 2}e", b)]
            check_summary(f"{v}/feature", st[f"observation/{v}/feature"], halves, [T, len(blobs[0]) // 2], preview)
            check(st[f"observation/{v}/feature"]["dtype"] == "float16", f"{v}/feature dtype")


# ---- corruptions made outside the project -------------------------------------------------------

@case
def corrupt_length_bitflip(ctx):
    root = ctx.fresh_set()
    rel = shard(root, "demo_pick_place")
    off, _ = records(root, rel)[1]
    flip_bit(f"{root}/{rel}", off + 1, 3)
    expect_verify(ctx, root, "corrupted_length", rel, off)


@case
def corrupt_length_high_bit(ctx):
    # A length made huge: caught by the header checksum before it is used.
    root = ctx.fresh_set()
    rel = shard(root, "demo_drawer")
    flip_bit(f"{root}/{rel}", 7, 7)
    expect_verify(ctx, root, "corrupted_length", rel, 0)


@case
def corrupt_header_crc(ctx):
    root = ctx.fresh_set()
    rel = shard(root, "demo_push")
    off, _ = records(root, rel)[2]
    flip_bit(f"{root}/{rel}", off + 9, 5)
    expect_verify(ctx, root, "corrupted_length", rel, off)


@case
def corrupt_payload(ctx):
    root = ctx.fresh_set()
    rel = shard(root, "demo_drawer")
    off, n = records(root, rel)[2]
    flip_bit(f"{root}/{rel}", off + 12 + n // 2, 0)
    expect_verify(ctx, root, "corrupted_payload", rel, off + 12)


@case
def corrupt_payload_first_and_last_byte(ctx):
    for which in (0, -1):
        root = ctx.fresh_set(f"set{which}")
        rel = shard(root, "demo_push")
        off, n = records(root, rel)[which]
        flip_bit(f"{root}/{rel}", off + 12 + (0 if which == 0 else n - 1), 6)
        expect_verify(ctx, root, "corrupted_payload", rel, off + 12)


@case
def corrupt_footer_crc(ctx):
    root = ctx.fresh_set()
    rel = shard(root, "demo_pick_place")
    recs = records(root, rel)
    off, n = recs[-1]  # the file's very last bytes
    flip_bit(f"{root}/{rel}", off + 12 + n + 3, 7)
    expect_verify(ctx, root, "corrupted_payload", rel, off + 12)


@case
def forged_bad_example(ctx):
    # A damaged payload with a recomputed checksum: framing holds, the Example does not.
    root = ctx.fresh_set()
    rel = shard(root, "demo_drawer")
    off, n = records(root, rel)[1]
    path = f"{root}/{rel}"
    with open(path, "r+b") as f:
        data = bytearray(f.read())
        check(data[off + 12] == 0x0A, "payload does not start with Example.features")
        data[off + 12] = 0x0F  # field 1, wire type 7: no such wire type
        data[off + 12 + n:off + 16 + n] = struct.pack("<I", td.mask(td.crc32c(bytes(data[off + 12:off + 12 + n]))))
        f.seek(0)
        f.write(data)
    expect_verify(ctx, root, "bad_example", rel, off)


@case
def truncate_at_every_boundary(ctx):
    pristine = ctx.fresh_set("pristine")
    rel = shard(pristine, "demo_push")
    for k, (off, _) in enumerate(records(pristine, rel)):
        root = ctx.fresh_set(f"cut{k}")
        truncate(f"{root}/{rel}", off)  # keeps records 0..k-1 whole
        # Framing is sound, so the size disagreement with the manifest is what verify sees.
        got = expect_verify(ctx, root, "manifest_mismatch", rel, off)
        check(str(off) in got[3], f"message does not give the size {off}: {got[3]}")


@case
def truncate_inside_header(ctx):
    pristine = ctx.fresh_set("pristine")
    rel = shard(pristine, "demo_drawer")
    recs = records(pristine, rel)
    for k, (off, _) in enumerate(recs):
        for cut in ((1, 8, 11) if k in (0, len(recs) - 1) else (6,)):
            root = ctx.fresh_set(f"cut{k}_{cut}")
            truncate(f"{root}/{rel}", off + cut)
            expect_verify(ctx, root, "truncated_header", rel, off)


@case
def truncate_inside_payload(ctx):
    pristine = ctx.fresh_set("pristine")
    rel = shard(pristine, "demo_pick_place")
    recs = records(pristine, rel)
    for k, (off, n) in enumerate(recs):
        cuts = (12, 13, 12 + n // 2, 12 + n, 12 + n + 3)  # no payload .. footer short by 1
        for cut in (cuts if k in (0, len(recs) - 1) else cuts[2:3]):
            root = ctx.fresh_set(f"cut{k}_{cut}")
            truncate(f"{root}/{rel}", off + cut)
            expect_verify(ctx, root, "truncated_payload", rel, off + 12)


@case
def appended_garbage(ctx):
    # Bytes after the last record: a header that does not check out, at the old file end.
    root = ctx.fresh_set()
    rel = shard(root, "demo_drawer")
    size = os.path.getsize(f"{root}/{rel}")
    with open(f"{root}/{rel}", "ab") as f:
        f.write(b"\x05" + b"\x00" * 15)
    expect_verify(ctx, root, "corrupted_length", rel, size)


@case
def removed_shard(ctx):
    root = ctx.fresh_set()
    rel = shard(root, "demo_push")
    os.remove(f"{root}/{rel}")
    expect_verify(ctx, root, "missing_file", rel, no_offset=True)


@case
def removed_index(ctx):
    root = ctx.fresh_set()
    rel = index_of(root, "demo_pick_place")
    os.remove(f"{root}/{rel}")
    expect_verify(ctx, root, "missing_file", rel, no_offset=True)


@case
def index_bitflip(ctx):
    root = ctx.fresh_set()
    rel = index_of(root, "demo_drawer")
    flip_bit(f"{root}/{rel}", 32 + 24 * 1 + 2, 1)  # entry 1's offset field
    expect_verify(ctx, root, "index_mismatch", rel)


@case
def manifest_edit_unsealed(ctx):
    # A hand edit of any value breaks the seal.
    root = ctx.fresh_set()
    m = load_manifest(root)
    m["subsets"]["demo_push"]["shards"][0]["steps"] += 1
    m["subsets"]["demo_push"]["steps"] += 1
    save_manifest(root, m, reseal=False)
    expect_verify(ctx, root, "manifest_mismatch", "manifest.json", no_offset=True)


@case
def manifest_edit_resealed_crc(ctx):
    # A careful forger also reseals: the shard's whole-file checksum then disagrees.
    root = ctx.fresh_set()
    m = load_manifest(root)
    sh = m["subsets"]["demo_pick_place"]["shards"][0]
    sh["crc32c"] = f"{int(sh['crc32c'], 16) ^ 1:08x}"
    save_manifest(root, m, reseal=True)
    expect_verify(ctx, root, "manifest_mismatch", sh["file"], 0)


@case
def manifest_edit_resealed_size(ctx):
    root = ctx.fresh_set()
    m = load_manifest(root)
    sh = m["subsets"]["demo_drawer"]["shards"][0]
    real = sh["bytes"]
    sh["bytes"] += 100
    m["subsets"]["demo_drawer"]["bytes"] += 100
    save_manifest(root, m, reseal=True)
    got = expect_verify(ctx, root, "manifest_mismatch", sh["file"], real)
    check(str(real) in got[3] and str(real + 100) in got[3], f"message does not give both sizes: {got[3]}")


@case
def manifest_edit_resealed_episodes(ctx):
    root = ctx.fresh_set()
    m = load_manifest(root)
    sh = m["subsets"]["demo_push"]["shards"][0]
    sh["episodes"] += 1
    m["subsets"]["demo_push"]["episodes"] += 1
    save_manifest(root, m, reseal=True)
    expect_verify(ctx, root, "manifest_mismatch", sh["file"])


@case
def manifest_names_missing_file(ctx):
    root = ctx.fresh_set()
    m = load_manifest(root)
    sh = m["subsets"]["demo_drawer"]["shards"][0]
    sh["file"] = "demo_drawer/shard-00007.tfrecord"
    save_manifest(root, m, reseal=True)
    expect_verify(ctx, root, "missing_file", sh["file"], no_offset=True)


@case
def unlisted_shard(ctx):
    root = ctx.fresh_set()
    src = shard(root, "demo_drawer")
    extra = "demo_drawer/shard-00001.tfrecord"
    shutil.copyfile(f"{root}/{src}", f"{root}/{extra}")
    expect_verify(ctx, root, "unlisted_file", extra, no_offset=True)
    # Readers ignore it: inspect still sees the manifest's episodes only.
    j = json.loads(ctx.run("inspect", root, "--json", rc=0).stdout)
    check(sum(s["episodes"] for s in j["subsets"].values()) == DEMO_EPISODES, "inspect counted the unlisted shard")


@case
def verify_all_lists_every_problem(ctx):
    root = ctx.fresh_set()
    drawer = shard(root, "demo_drawer")
    off, n = records(root, drawer)[1]
    flip_bit(f"{root}/{drawer}", off + 12 + n // 3, 2)
    os.remove(f"{root}/{index_of(root, 'demo_push')}")
    pick = shard(root, "demo_pick_place")
    poff, _ = records(root, pick)[-1]
    truncate(f"{root}/{pick}", poff + 5)
    shutil.copyfile(f"{root}/{index_of(root, 'demo_drawer')}", f"{root}/demo_push/shard-00003.index")
    with open(f"{root}/demo_pick_place/shard-00001.tfrecord.tmp", "wb") as f:
        f.write(b"left by an interrupted writer")
    want = [("corrupted_payload", f"{root}/{drawer}", off + 12),
            ("truncated_header", f"{root}/{pick}", poff),
            ("missing_file", f"{root}/{index_of(root, 'demo_push')}", None),
            ("unlisted_file", f"{root}/demo_pick_place/shard-00001.tfrecord.tmp", None),
            ("unlisted_file", f"{root}/demo_push/shard-00003.index", None)]
    p = ctx.run("verify", root, "--all", rc=2)
    got = [(k, f, o) for k, f, o, _ in problems_of(p.stderr)]
    for w in want:
        check(w in got, f"verify --all does not report {w}; it reports {got}")
    check(len(got) == len(want), f"verify --all reports {len(got)} problems, expected {len(want)}: {got}")
    check(re.search(rf"^rold verify: {len(want)} problems found", p.stderr, re.M), f"summary line: {p.stderr}")
    p = ctx.run("verify", root, rc=2)
    check(len(problems_of(p.stderr)) == 1, "verify without --all reports more than the first problem")
    check("--all" in p.stderr, "verify without --all does not point to --all")


@case
def decoder_detects_corruption(ctx):
    # The independent decoder must itself fail on damage, or its passes would mean nothing.
    root = ctx.fresh_set()
    rel = shard(root, "demo_push")
    off, n = records(root, rel)[1]
    flip_bit(f"{root}/{rel}", off + 12 + 5, 4)
    d = subprocess.run([sys.executable, td.__file__, root, "-q"], capture_output=True, text=True)
    check(d.returncode == 1, f"decoder exited {d.returncode} on a damaged set")
    check(f"{root}/{rel}: offset {off + 12}: corrupted record payload" in d.stderr, f"decoder said {d.stderr!r}")
    root = ctx.fresh_set("seal")
    m = load_manifest(root)
    m["created_by"] = "someone else"
    save_manifest(root, m, reseal=False)
    d = subprocess.run([sys.executable, td.__file__, root, "-q"], capture_output=True, text=True)
    check(d.returncode == 1 and "manifest_crc32c" in d.stderr, f"decoder missed a broken seal: {d.stderr!r}")
    # And rold agrees that an edited created_by breaks the seal.
    expect_verify(ctx, root, "manifest_mismatch", "manifest.json", no_offset=True)


if __name__ == "__main__":
    sys.exit(harness.main("cli_test", lambda a: make_pristine(a.rold, os.path.join(a.work, "pristine")),
                          lambda a: Ctx(a.rold, a.work, a.version, a.case), failures=(td.Problem,),
                          options=[("--version", "0.1.0")]))
