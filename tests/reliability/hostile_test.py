#!/usr/bin/env python3
"""The hostile-input corpus (issue 17 item 6): one table, one case per bad input, each run
through the `rold` binary and checked for the exact error (the file, offset or key, and what
was expected), the exit status, and that no output was damaged: the output directory of a
refused command is absent, or unchanged when it existed before.

  hostile_test.py --rold BIN --work DIR CASE     run one case (exit 0 = pass)
  hostile_test.py --rold BIN --work DIR --make-fixture
  hostile_test.py --rold BIN --work DIR --show   every case's exit status and message
  hostile_test.py --list

The areas: TFRecord framing and tf.train.Example of a TFDS source, features.json and
dataset_info.json, robomimic HDF5 files, the subset registry, the training configuration and
checkpoints (init.* of a run). Server requests are the C++ table of
tests/reliability/hostile_requests_test.cc. The inputs are made by the writers of
tests/cli/ingest_test.py and the simulator (`rold sim downstream`), imported, not copied.
"""
import json
import os
import shutil
import struct
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "cli"))
import harness  # noqa: E402
import ingest_test as it  # noqa: E402  (the independent TFDS writer, its registry and sources)
import train_test  # noqa: E402  (the training fixture and config)
from harness import Failure, check, snapshot  # noqa: E402

harness.CASES.clear()  # the imported scripts' cases are theirs

FLAT_DIR = os.path.join(it.FLAT, "0.1.0")
FLAT_TRAIN0 = it.FLAT_TRAIN0  # 4 episodes
DICT_DIR = os.path.join(it.DICT, "0.1.0")


# ---- the table -------------------------------------------------------------------------------------
# name -> (area, make(ctx) -> Run, rc, the text stderr must hold: str.format'ed with W, the
# case's work directory, and the Run's values)

TABLE = {}


class Run:
    """A command to run, the directory it must not damage (absent before: absent after), and
    the values the expected message is formatted with ({W} is the case's work directory)."""

    def __init__(self, args, guarded, **values):
        self.args, self.guarded, self.values = args, guarded, values


def register(area, name, rc, message, make):
    TABLE[name] = (area, make, rc, message)
    harness.CASES[name] = lambda ctx: run_case(ctx, name)


def hostile(area, rc, message):
    """Decorator: the function (named as the case) makes the case's Run."""
    def add(make):
        register(area, make.__name__, rc, message, make)
        return make
    return add


def run_case(ctx, name):
    area, make, rc, message = TABLE[name]
    r = make(ctx)
    before = snapshot(r.guarded) if os.path.exists(r.guarded) else None
    p = subprocess.run([ctx.rold, *r.args], capture_output=True, text=True, timeout=300)
    after = snapshot(r.guarded) if os.path.exists(r.guarded) else None
    want = message.format(W=ctx.work, **r.values)
    if ctx.show:
        print(f"{name} [{area}]: exit {p.returncode}\n  {p.stderr.strip()}")
        return
    check(p.returncode == rc, f"{name}: exit {p.returncode}, expected {rc}: {p.stderr.strip()[-1500:]}")
    check(want in p.stderr, f"{name}: stderr does not hold the expected error\n  expected: {want}\n"
                            f"  got: {p.stderr.strip()[-1500:]}")
    if before is None:
        check(after is None, f"{name}: the refused command created {r.guarded}")
    else:
        changed = sorted(k for k in set(before) | set(after or {}) if before.get(k) != (after or {}).get(k))
        check(changed == [], f"{name}: the refused command changed {changed} under {r.guarded}")
    verify = getattr(r, "verify", None)
    if verify:  # a shard set written without the bad record: whole and valid
        v = subprocess.run([ctx.rold, "verify", verify], capture_output=True, text=True, timeout=300)
        check(v.returncode == 0, f"{name}: the output written beside the loss does not verify: {v.stdout}{v.stderr}")
    print(f"{name} [{area}]: exit {rc}: {want}")


# ---- the fixture ------------------------------------------------------------------------------------

def make_fixture(rold, where):
    """The training shards of tests/cli/train_test.py, a tiny trained run (the pristine
    checkpoint the checkpoint cases damage copies of) and robomimic lift demos."""
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    train_test.make_fixture(rold, os.path.join(tmp, "train"))
    p = subprocess.run([rold, "sim", "downstream", "--output", os.path.join(tmp, "robomimic"), "--tasks", "lift",
                        "--demos", "2"], capture_output=True, text=True, timeout=300)
    check(p.returncode == 0, f"rold sim downstream exited {p.returncode}: {p.stderr[-2000:]}")
    with open(os.path.join(tmp, "ata.yaml"), "w") as f:
        f.write(train_test.CONFIG.replace("STEPS", "20"))
    shutil.rmtree(where, ignore_errors=True)
    os.replace(tmp, where)
    args = ["train", "--config", os.path.join(where, "ata.yaml"), "--set", f"run={os.path.join(where, 'run')}",
            "--set", f"data.shards={os.path.join(where, 'train', 'shards')}", "--quiet"]
    p = subprocess.run([rold, *args], capture_output=True, text=True, timeout=300)
    check(p.returncode == 0, f"rold {' '.join(args)} exited {p.returncode}: {p.stderr[-2000:]}")


class Ctx:
    def __init__(self, rold, work, name, show=False):
        self.rold = rold
        self.fixture = os.path.join(work, "fixture")
        self.work = os.path.join(work, name)
        self.show = show
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        if not os.path.exists(os.path.join(self.fixture, "run", "latest")):
            make_fixture(rold, self.fixture)
        self.shards = os.path.join(self.fixture, "train", "shards")
        self.run_dir = os.path.join(self.fixture, "run")
        self.registry = os.path.join(self.work, "registry.yaml")

    # -- TFDS sources
    def sources(self):
        """A fresh copy of ingest_test.py's two datasets and their registry; where each record is."""
        inp = os.path.join(self.work, "in")
        where = it.write_sources(inp)
        with open(self.registry, "w") as f:
            f.write(it.REGISTRY)
        return inp, where

    def ingest(self, inp, *flags, registry=None, **values):
        out = os.path.join(self.work, "out")
        return Run(["ingest", "--registry", registry or self.registry, "--input", inp, "--output", out,
                    "--workers", "1", "--quiet", *flags], out, **values)

    def record(self, where, k):
        """(offset, payload length) of record k of franka_pose's first train shard."""
        _, off = where["franka_pose"][(FLAT_TRAIN0, k)]
        with open(os.path.join(self.work, "in", FLAT_TRAIN0), "rb") as f:
            f.seek(off)
            (n,) = struct.unpack("<Q", f.read(8))
        return off, n

    def registry_edit(self, old, new):
        """The sources, and a registry with one piece of ingest_test.py's replaced."""
        inp, _ = self.sources()
        check(old in it.REGISTRY, f"{old!r} is not in the registry")
        with open(self.registry, "w") as f:
            f.write(it.REGISTRY.replace(old, new, 1))
        return inp

    # -- training
    def train(self, config_text, *sets):
        cfg = os.path.join(self.work, "train.yaml")
        with open(cfg, "w") as f:
            f.write(config_text)
        run = os.path.join(self.work, "run")
        return Run(["train", "--config", cfg, "--set", f"run={run}", "--set", f"data.shards={self.shards}",
                    "--quiet", *sets], run, cfg=cfg)

    def config_edit(self, old, new):
        text = train_test.CONFIG.replace("STEPS", "10")
        check(old in text, f"{old!r} is not in the config")
        return self.train(text.replace(old, new, 1))

    def checkpoint_copy(self):
        """A copy of the fixture run's latest checkpoint, for damaging."""
        with open(os.path.join(self.run_dir, "latest")) as f:
            name = f.read().strip()
        d = os.path.join(self.work, "ckpt", name)
        shutil.copytree(os.path.join(self.run_dir, name), d)
        return d

    def lpg_from(self, ata, **values):
        r = self.train(train_test.CONFIG.replace("stage: ata", "stage: lpg").replace("STEPS", "10"),
                       "--set", f"init.ata={ata}")
        r.values.update(values, ckpt=ata)
        return r


flip = it.flip_bit  # flip(path, offset, bit)


def edit_json(path, fn):
    with open(path) as f:
        j = json.load(f)
    fn(j)
    with open(path, "w") as f:
        json.dump(j, f, indent=2)


def leaf(j, *path):
    """The features.json node of a TFDS leaf: leaf(j, 'steps', 'action')."""
    node = j["featuresDict"]["features"][path[0]]
    for p in path[1:]:
        if "sequence" in node:
            node = node["sequence"]["feature"]
        node = node["featuresDict"]["features"][p]
    return node


# ---- TFRecord framing (formats.md 1) ---------------------------------------------------------------
# A damaged record is lost source data: the rest of its shard file cannot be framed, so it and
# the records after it are dropped, counted and named (file, offset); the run exits 5 with the
# WARNING line of docs/ingest.md. "No output damaged": the output holds every other episode and
# verifies (the guarded directory is the one of a refused command only).

def framing(ctx, damage):
    inp, where = ctx.sources()
    off, n = ctx.record(where, 1)
    path = os.path.join(inp, FLAT_TRAIN0)
    at = damage(path, off, n)
    return beside_loss(ctx.ingest(inp, at=at, file=FLAT_TRAIN0, n=n, left=os.path.getsize(path) - (off + 12)))


def beside_loss(r):
    """An ingest that writes its output without the lost records: the output must verify (and
    nothing else is guarded)."""
    r.verify = r.guarded
    r.guarded = r.guarded + ".none"
    return r


def lost_line(reason):
    return ("rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: " + reason)


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: corrupted record length: header checksum mismatch [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_length_bitflip(ctx):
    return framing(ctx, lambda p, off, n: (flip(p, off + 2, 3), off)[1])


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: corrupted record length: header checksum mismatch [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_length_crc_bitflip(ctx):
    return framing(ctx, lambda p, off, n: (flip(p, off + 9, 0), off)[1])


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: corrupted record payload: payload checksum mismatch [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_payload_bitflip(ctx):
    return framing(ctx, lambda p, off, n: (flip(p, off + 12 + n // 2, 5), off + 12)[1])


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: corrupted record payload: payload checksum mismatch [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_footer_crc_bitflip(ctx):
    return framing(ctx, lambda p, off, n: (flip(p, off + 12 + n + 1, 7), off + 12)[1])


def truncate(path, size):
    with open(path, "r+b") as f:
        f.truncate(size)


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: truncated record header: 5 bytes left, a header needs 12 [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_truncated_in_header(ctx):
    return framing(ctx, lambda p, off, n: (truncate(p, off + 5), off)[1])


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: truncated record payload: length {n} plus 4 checksum bytes, but only {left} bytes left [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_truncated_in_payload(ctx):
    return framing(ctx, lambda p, off, n: (truncate(p, off + 12 + n // 3), off + 12)[1])


@hostile("tfrecord", 5, 'rold ingest: WARNING: 3 source episodes lost (first: franka_pose, {file} offset {at}: truncated record payload: length 1152921504606846976 plus 4 checksum bytes, but only {left} bytes left [corrupt_record]); the shard set omits them; --allow-data-loss to accept')
def tfrecord_length_of_an_exabyte(ctx):
    def damage(p, off, n):
        from tfrecord_decode import crc32c
        with open(p, "r+b") as f:
            f.seek(off)
            head = struct.pack("<Q", 1 << 60)
            c = crc32c(head)
            masked = ((((c >> 15) | (c << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF
            f.write(head + struct.pack("<I", masked))
        return off + 12
    return framing(ctx, damage)


# ---- tf.train.Example (a record whose framing is intact but whose payload is not an episode) ------

def forged(ctx, payload_of):
    """Record 1 of the shard replaced by a correctly framed record holding payload_of(old)."""
    from tfrecord_decode import crc32c
    inp, where = ctx.sources()
    off, n = ctx.record(where, 1)
    p = os.path.join(inp, FLAT_TRAIN0)
    with open(p, "rb") as f:
        data = f.read()
    old = data[off + 12:off + 12 + n]
    new = payload_of(old)
    rec = it.tfrecord(new)
    with open(p, "wb") as f:
        f.write(data[:off] + rec + data[off + 12 + n + 4:])
    # The values the messages give: the Example's first length (the varint after its first
    # tag) and episode 1's steps.
    first_len, shift = 0, 0
    for b in new[1:11]:
        first_len |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            break
    T = len(it.flat_episode(1)["steps/action"])
    return beside_loss(ctx.ingest(inp, at=off, file=FLAT_TRAIN0, n=first_len, T=T, v=7 * T))


EXAMPLE_DROP = "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at}: "


@hostile("example", 5, 'rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at}: record is not a valid tf.train.Example: malformed tf.train.Example: varint longer than 10 bytes (at payload byte 10) [decode_error]); the shard set omits it; --allow-data-loss to accept')
def example_not_a_protobuf(ctx):
    return forged(ctx, lambda old: b"\xff" * len(old))


@hostile("example", 5, 'rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at}: record is not a valid tf.train.Example: malformed tf.train.Example: length {n} runs past the end of its message (at payload byte 3) [decode_error]); the shard set omits it; --allow-data-loss to accept')
def example_truncated_protobuf(ctx):
    return forged(ctx, lambda old: old[: len(old) // 2])


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'episode_metadata/file_path': missing key (declared in features.json) [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_empty_payload(ctx):
    return forged(ctx, lambda old: b"")


def episode_payload(change):
    """Episode 1 of franka_pose encoded after change(leaves, episode) -> leaves."""
    import random
    ep = it.flat_episode(1)
    leaves = change(list(it.FLAT_LEAVES), ep)
    return lambda old: it.encode_episode(leaves, ep, random.Random(3))


def without(key):
    return lambda leaves, ep: [l for l in leaves if l.key != key]


def as_kind(key, dtype):
    def change(leaves, ep):
        return [it.Leaf(l.key, l.kind, dtype, l.shape) if l.key == key else l for l in leaves]
    return change


def short_action(leaves, ep):
    ep["steps/action"] = [a[:7] for a in ep["steps/action"]]
    return leaves


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'steps/discount': has {T} steps, but 'steps/action' has 0 [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_without_the_action(ctx):
    return forged(ctx, episode_payload(without("steps/action")))


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'steps/action': {v} values is not a multiple of the per-step size 8 [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_action_with_7_of_8_values_per_step(ctx):
    return forged(ctx, episode_payload(short_action))


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'steps/action': wrong list type: dtype float32 expects a float_list, found a int64_list [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_action_as_int64(ctx):
    return forged(ctx, episode_payload(as_kind("steps/action", "int64")))


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'steps/is_first': wrong list type: dtype bool expects a int64_list, found a float_list [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_is_first_as_float(ctx):
    return forged(ctx, episode_payload(as_kind("steps/is_first", "float32")))


@hostile("example", 5, "rold ingest: WARNING: 1 source episode lost (first: franka_pose, {file} offset {at} key 'steps/is_first': missing key (declared in features.json; 'steps/action' has {T} steps) [decode_error]); the shard set omits it; --allow-data-loss to accept")
def example_without_is_first(ctx):
    return forged(ctx, episode_payload(without("steps/is_first")))


# ---- features.json and dataset_info.json: whole-run errors, nothing written ------------------------

def features(ctx, change, dataset=FLAT_DIR):
    inp, _ = ctx.sources()
    p = os.path.join(inp, dataset, "features.json")
    if callable(change):
        edit_json(p, change)
    else:
        with open(p, "w") as f:
            f.write(change)
    return ctx.ingest(inp, fj=p)


@hostile("features.json", 2, 'rold ingest: {fj}: features.json: not valid JSON')
def features_json_cut_in_half(ctx):
    inp, _ = ctx.sources()
    p = os.path.join(inp, FLAT_DIR, "features.json")
    truncate(p, os.path.getsize(p) // 2)
    return ctx.ingest(inp, fj=p)


@hostile("features.json", 2, 'rold ingest: {fj}: features.json: the root feature must be a FeaturesDict')
def features_json_an_array(ctx):
    return features(ctx, "[1, 2, 3]")


@hostile("features.json", 2, "rold ingest: {fj}: features.json: no steps Dataset (an RLDS dataset has a 'steps' sequence)")
def features_json_without_steps(ctx):
    return features(ctx, lambda j: j["featuresDict"]["features"].pop("steps"))


@hostile("features.json", 2, "rold ingest: {fj}: key 'steps/action': subset 'franka_pose': action key is not in features.json")
def features_json_action_leaf_removed(ctx):
    return features(ctx, lambda j: leaf(j, "steps")["sequence"]["feature"]["featuresDict"]["features"].pop("action"))


@hostile("features.json", 2, "rold ingest: {fj}: key 'steps/action': features.json: only scalar string tensors are supported")
def features_json_action_of_string_dtype(ctx):
    return features(ctx, lambda j: leaf(j, "steps", "action")["tensor"].__setitem__("dtype", "string"))


@hostile("features.json", 2, "rold ingest: {fj}: key 'steps/action': features.json: unsupported dtype 'complex256'")
def features_json_action_of_unknown_dtype(ctx):
    return features(ctx, lambda j: leaf(j, "steps", "action")["tensor"].__setitem__("dtype", "complex256"))


@hostile("features.json", 2, "rold ingest: {fj}: key 'steps/action': features.json: dimension -8 is negative")
def features_json_action_of_negative_shape(ctx):
    return features(ctx, lambda j: leaf(j, "steps", "action")["tensor"]["shape"].__setitem__("dimensions", ["-8"]))


@hostile("features.json", 2, "rold ingest: {fj}: key 'steps/action': subset 'franka_pose': action mapping does not fit: slot gripper maps source dimension 7, but the source action has 7 dimensions")
def features_json_action_of_shape_7(ctx):
    return features(ctx, lambda j: leaf(j, "steps", "action")["tensor"]["shape"].__setitem__("dimensions", ["7"]))


@hostile("features.json", 2, "rold ingest: {fj}: features.json: no steps Dataset (an RLDS dataset has a 'steps' sequence)")
def features_json_steps_not_a_dataset(ctx):
    return features(ctx, lambda j: j["featuresDict"]["features"].__setitem__("steps", leaf(j, "steps", "action")))


def info(ctx, change):
    inp, _ = ctx.sources()
    p = os.path.join(inp, FLAT_DIR, "dataset_info.json")
    edit_json(p, change)
    return ctx.ingest(inp, info=p)


@hostile("dataset_info.json", 2, 'rold ingest: {info}: dataset_info.json: no "splits"')
def dataset_info_without_splits(ctx):
    return info(ctx, lambda j: j.pop("splits"))


@hostile("dataset_info.json", 2, "rold ingest: {info}: dataset_info.json: split 'train': shardLengths entry is not an integer")
def dataset_info_shard_lengths_not_numbers(ctx):
    return info(ctx, lambda j: j["splits"][0].__setitem__("shardLengths", ["four", "x"]))


@hostile("dataset_info.json", 3, "rold ingest: {W}/in/{third}: shard 0 of split 'train' listed in dataset_info.json is missing")
def dataset_info_names_a_third_shard(ctx):
    r = info(ctx, lambda j: j["splits"][0]["shardLengths"].append("4"))
    r.values["third"] = os.path.join(FLAT_DIR, it.shard_name(it.FLAT, "train", 0, 3))
    return r


# ---- robomimic HDF5 -----------------------------------------------------------------------------------

ROBOMIMIC_REGISTRY = """\
version: 1
defaults: {image_encoder: none, text_encoder: hashed:32}
subsets:
  lift_ph:
    format: robomimic
    dataset: lift/ph/image.hdf5
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    instruction_text: lift the cube
"""


def robomimic(ctx, damage):
    """A copy of the fixture's lift demos, the PH file damaged, ingested as subset lift_ph."""
    inp = os.path.join(ctx.work, "in")
    shutil.copytree(os.path.join(ctx.fixture, "robomimic"), inp)
    p = os.path.join(inp, "lift", "ph", "image.hdf5")
    damage(p)
    reg = os.path.join(ctx.work, "registry.yaml")
    with open(reg, "w") as f:
        f.write(ROBOMIMIC_REGISTRY)
    return ctx.ingest(inp, registry=reg, h5=p)


@hostile("robomimic", 2, "rold ingest: {h5}: not a readable HDF5 file")
def robomimic_empty_file(ctx):
    return robomimic(ctx, lambda p: truncate(p, 0))


@hostile("robomimic", 2, "rold ingest: {h5}: not a readable HDF5 file")
def robomimic_not_hdf5(ctx):
    def damage(p):
        with open(p, "wb") as f:
            f.write(b"this is not an HDF5 file\n" * 100)
    return robomimic(ctx, damage)


@hostile("robomimic", 2, "rold ingest: {h5}: cannot open HDF5 file")
def robomimic_truncated_to_half(ctx):
    return robomimic(ctx, lambda p: truncate(p, os.path.getsize(p) // 2))


@hostile("robomimic", 2, "rold ingest: {h5}: cannot open HDF5 file")
def robomimic_superblock_bitflip(ctx):
    return robomimic(ctx, lambda p: flip(p, 9, 2))


# Files on which libhdf5 1.10 itself crashes or hangs (found by the fuzzing hours; kept in
# tests/fuzz/known/): the child that reads each robomimic file first turns them into errors.
KNOWN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fuzz", "known")


def robomimic_known(ctx, name, *args):
    r = robomimic(ctx, lambda p: shutil.copyfile(os.path.join(KNOWN, name), p))
    r.args += list(args)
    return r


@hostile("robomimic", 2, "rold ingest: {h5}: libhdf5 crashed reading the file (signal 11, Segmentation fault): "
                         "the file is corrupt; not ingested")
def robomimic_libhdf5_segfaults_in_its_metadata_cache(ctx):
    return robomimic_known(ctx, "robomimic-libhdf5-segv-accum-read")


@hostile("robomimic", 2, "rold ingest: {h5}: libhdf5 crashed reading the file (signal 11, Segmentation fault): "
                         "the file is corrupt; not ingested")
def robomimic_libhdf5_segfaults_on_a_vlen_attribute(ctx):
    return robomimic_known(ctx, "robomimic-libhdf5-vlen-negative-memcpy")


@hostile("robomimic", 2, "rold ingest: {h5}: libhdf5 did not finish reading the file within 3 s (it hangs on some "
                         "corrupt files): not ingested")
def robomimic_libhdf5_hangs_on_a_global_heap(ctx):
    return robomimic_known(ctx, "robomimic-vlen-attribute-global-heap-hang", "--hdf5-check-seconds", "3")


@hostile("robomimic", 3, "rold ingest: {h5}: no robomimic HDF5 file for subset 'lift_ph'")
def robomimic_file_missing_of_a_subset_asked_for(ctx):
    r = robomimic(ctx, os.remove)
    r.args += ["--subsets", "lift_ph"]
    return r


# ---- the subset registry (docs/registry.md) -------------------------------------------------------------

@hostile("registry", 1, "rold ingest: {W}/registry.yaml: registry: not valid YAML: yaml-cpp: error at line 2, column 9: "
                        "end of sequence flow not found")
def registry_not_yaml(ctx):
    inp, _ = ctx.sources()
    with open(ctx.registry, "w") as f:
        f.write("subsets: [unclosed\n  franka: {")
    return ctx.ingest(inp)


@hostile("registry", 2, "rold ingest: {W}/in/{flatdir}/features.json: key 'steps/action_pose': subset 'franka_pose': "
                        "action key is not in features.json")
def registry_action_key_not_in_features(ctx):
    return ctx.ingest(ctx.registry_edit("keys: [action]", "keys: [action_pose]"), flatdir=FLAT_DIR)


# One edit of ingest_test.py's registry each.
REGISTRY_EDITS = [  # (case, exit status, message, text of the file, replaced by)
    ('registry_version_2', 1,
     "rold ingest: {W}/registry.yaml: key 'version': registry: top level: only version 1 is supported",
     'version: 1', 'version: 2'),
    ('registry_unknown_default', 1,
     "rold ingest: {W}/registry.yaml: key 'defaults.low_quantil': registry: defaults: unknown field (expected one of: checks, high_quantile, image_encoder, image_size, jpeg_quality, keep_jpeg, low_quantile, text_encoder)",
     '  low_quantile: 0.01', '  low_quantil: 0.01'),
    ('registry_unknown_subset_field', 1,
     "rold ingest: {W}/registry.yaml: key 'embodyment': registry: subset 'franka_pose': unknown field (expected one of: action, canonical_view, checks, dataset, downstream, embodiment, exclude_kind, format, gripper, include, instruction, instruction_text, language_embedding, reason, state, views)",
     '    embodiment: franka', '    embodyment: franka'),
    ('registry_index_of_6', 1,
     "rold ingest: {W}/registry.yaml: key 'action.index': registry: subset 'franka_pose': needs 7 entries (x, y, z, roll, pitch, yaw, gripper), -1 or null = absent",
     'index: [0, 1, 2, null, null, null, 7]', 'index: [0, 1, 2, null, null, 7]'),
    ('registry_unknown_rotation', 1,
     "rold ingest: {W}/registry.yaml: key 'action.rotation': registry: subset 'franka_pose': unknown rotation representation 'quaternion_abcd' (expected none, euler, euler_degrees, quaternion_xyzw, quaternion_wxyz, axis_angle or matrix)",
     'rotation: quaternion_xyzw', 'rotation: quaternion_abcd'),
    ('registry_inverted_gripper_range', 1,
     "rold ingest: {W}/registry.yaml: key 'gripper.range': registry: subset 'franka_pose': needs low < high",
     'range: [0, 0.08]', 'range: [0.08, 0]'),
    ('registry_quantiles_crossed', 1,
     "rold ingest: {W}/registry.yaml: key 'defaults.low_quantile': registry: defaults: needs 0 <= low_quantile < high_quantile <= 1",
     '  high_quantile: 0.99', '  high_quantile: 0.005'),
    ('registry_bad_subset_name', 1,
     "rold ingest: {W}/registry.yaml: registry: subset 'franka/pose': subset names must match [A-Za-z0-9_.-]+",
     '  franka_pose:', '  franka/pose:'),
    ('registry_excluded_without_reason', 1,
     "rold ingest: {W}/registry.yaml: key 'exclude_kind': registry: subset 'google_dict': an excluded subset needs exclude_kind: navigation, bimanual, ambiguous_action, erratic or other",
     '    embodiment: google_robot', '    embodiment: google_robot\n    include: false'),
    ('registry_scale_of_wrong_length', 1,
     "rold ingest: {W}/registry.yaml: key 'action.scale': registry: subset 'franka_pose': must be a number or a list of 6 (or 7) numbers",
     'scale: [0.001, 0.001, 0.001, 1, 1, 1]', 'scale: [0.001, 0.001]'),
    ('registry_alias_inside_its_anchor', 1,  # found by registry_fuzz: the stack overflowed
     "rold ingest: {W}/registry.yaml: registry: line 10, column 16: nested deeper than 64 levels (an alias inside "
     "its own anchor?)",
     '  franka_pose:\n', '  franka_pose: &loop\n    loop: *loop\n'),
]
for _name, _rc, _message, _old, _new in REGISTRY_EDITS:
    register("registry", _name, _rc, _message, lambda ctx, old=_old, new=_new: ctx.ingest(ctx.registry_edit(old, new)))


# ---- the training configuration (docs/training.md) ------------------------------------------------------

# One edit of tests/cli/train_test.py's configuration each.
CONFIG_EDITS = [  # (case, exit status, message, text of the file, replaced by)
    ('config_unknown_top_key', 1,
     'rold train: {cfg}: 1 problem(s):\n  seeed: unknown key',
     "seed: 5", "seed: 5\nseeed: 6"),
    ('config_unknown_stage', 1,
     "rold train: {cfg}: stage: 'atta' is not ata, lpg, finetune, dp, act or lisa",
     "stage: ata", "stage: atta"),
    ('config_negative_steps', 1,
     'rold train: {cfg}: train.steps must be > 0',
     "steps: 10", "steps: -10"),
    ('config_batch_zero', 1,
     'rold train: {cfg}: train.batch must be > 0',
     "batch: 16", "batch: 0"),
    ('config_lr_a_string', 1,
     'rold train: {cfg}: 1 problem(s):\n  optim.peak_lr: expected a number, got "fast"',
     "peak_lr: 1.0e-3", "peak_lr: fast"),
    ('config_unknown_preset', 1,
     "rold train: {cfg}: model.preset: unknown preset 'gigantic' (paper, small, tiny)",
     "preset: tiny", "preset: gigantic"),
    ('config_heads_do_not_divide_d', 1,
     'rold train: {cfg}: model: d must be a positive multiple of heads',
     "heads: 2", "heads: 3"),
    ('config_not_yaml', 1,
     'rold train: {cfg}: YAML error: yaml-cpp: error at line 6, column 20: illegal flow end',
     "train: {batch: 16,", "train: {batch: 16,,]"),
    ('config_val_fraction_above_1', 1,
     'rold train: {cfg}: data.val_fraction must be in [0, 1]',
     "val_fraction: 0.1", "val_fraction: 1.5"),
    ('config_aliases_of_aliases', 1,  # a few hundred bytes a reader would expand to 10^10 nodes
     'rold train: {cfg}: line 3, column 10: more than 100000 nodes once its aliases are expanded (aliases of '
     'aliases multiply)',
     "seed: 5", "seed: 5\n" + "".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}' if i else 'a'] * 10)}]\n"
                                       for i in range(10))),
]
for _name, _rc, _message, _old, _new in CONFIG_EDITS:
    register("train config", _name, _rc, _message, lambda ctx, old=_old, new=_new: ctx.config_edit(old, new))


@hostile("train config", 3, 'rold train: {W}/no-such-shards/manifest.json: not a shard set: no manifest.json (a set becomes visible only when its writer finishes)')
def config_shards_missing(ctx):
    r = ctx.config_edit("seed: 5", "seed: 5")
    r.args[r.args.index(f"data.shards={ctx.shards}")] = f"data.shards={ctx.work}/no-such-shards"
    return r


# ---- checkpoints (docs/checkpoints.md): init.ata of an lpg run from a damaged checkpoint --------------

@hostile("checkpoint", 2, 'rold train: {ckpt}/model.safetensors: CRC-32C {crc}, state.json says {want_crc}')
def checkpoint_model_bitflip(ctx):
    d = ctx.checkpoint_copy()
    p = os.path.join(d, "model.safetensors")
    flip(p, 1000, 1)
    return ctx.lpg_from(d, crc=int(file_crc(p), 16), want_crc=load(d)["files"]["model.safetensors"]["crc32c"])


@hostile("checkpoint", 2, 'rold train: {ckpt}/model.safetensors: {size} bytes, state.json says {want_size}')
def checkpoint_model_truncated(ctx):
    d = ctx.checkpoint_copy()
    p = os.path.join(d, "model.safetensors")
    truncate(p, os.path.getsize(p) - 100)
    return ctx.lpg_from(d, size=os.path.getsize(p), want_size=load(d)["files"]["model.safetensors"]["bytes"])


@hostile("checkpoint", 2, 'rold train: {ckpt}/state.json: not a checkpoint state (expected an object with step and files)')
def checkpoint_state_not_json(ctx):
    d = ctx.checkpoint_copy()
    with open(os.path.join(d, "state.json"), "w") as f:
        f.write("{\"step\": 20, ")
    return ctx.lpg_from(d)


@hostile("checkpoint", 2, 'rold train: {ckpt}/state.json: not a checkpoint state (expected an object with step and files)')
def checkpoint_state_without_files(ctx):
    d = ctx.checkpoint_copy()
    edit_json(os.path.join(d, "state.json"), lambda j: j.pop("files"))
    return ctx.lpg_from(d)


def load(d):
    with open(os.path.join(d, "state.json")) as f:
        return json.load(f)


def file_crc(p):
    from tfrecord_decode import crc32c
    with open(p, "rb") as f:
        return f"{crc32c(f.read()):08x}"


def resealed(d, change):
    """The model file changed by change(bytes) -> bytes, and state.json updated to match: the
    damage the checksum cannot see, which the safetensors checks must."""
    from tfrecord_decode import crc32c
    p = os.path.join(d, "model.safetensors")
    with open(p, "rb") as f:
        data = change(f.read())
    with open(p, "wb") as f:
        f.write(data)
    edit_json(os.path.join(d, "state.json"),
              lambda j: j["files"]["model.safetensors"].update(bytes=len(data), crc32c=crc32c(data)))


def header_of(data):
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8:8 + n]), data[8 + n:]


def with_header(h, body):
    text = json.dumps(h).encode()
    return struct.pack("<Q", len(text)) + text + body


@hostile("checkpoint", 2, 'rold train: {ckpt}/model.safetensors: offset 0: HeaderTooLarge: header length 1099511627776 exceeds 100000000')
def checkpoint_safetensors_header_length_huge(ctx):
    d = ctx.checkpoint_copy()
    resealed(d, lambda data: struct.pack("<Q", 1 << 40) + data[8:])
    return ctx.lpg_from(d)


@hostile("checkpoint", 2, 'rold train: {ckpt}/model.safetensors: offset 8: InvalidHeaderDeserialization: header is not a JSON object')
def checkpoint_safetensors_header_not_json(ctx):
    d = ctx.checkpoint_copy()
    resealed(d, lambda data: data[:8] + b"!" + data[9:])
    return ctx.lpg_from(d)


def header_edited(ctx, edit):
    """An lpg run from a copy of the fixture's checkpoint whose model file has its safetensors
    header changed by edit(header, first tensor name, body) (which may return values for the
    message), the file's size and CRC-32C resealed in state.json."""
    d = ctx.checkpoint_copy()
    values = {}

    def change(data):
        h, body = header_of(data)
        name = sorted(k for k in h if k != "__metadata__")[0]
        got = edit(h, name, body)
        values.update(got if isinstance(got, dict) else {}, tensor=name)
        return with_header(h, body)
    resealed(d, change)
    return ctx.lpg_from(d, **values)


@hostile("checkpoint", 2, "rold train: {ckpt}/model.safetensors: key '{tensor}': TensorInvalidInfo: tensor '{tensor}' has 1048704 bytes, its dtype and shape need 128")
def checkpoint_safetensors_offsets_past_the_end(ctx):
    return header_edited(ctx, lambda h, name, body: h[name]["data_offsets"].__setitem__(1, h[name]["data_offsets"][1] + (1 << 20)))


@hostile("checkpoint", 2, "rold train: {ckpt}/model.safetensors: key '{tensor}': InvalidHeaderDeserialization: tensor '{tensor}': unknown dtype 'Q7'")
def checkpoint_safetensors_unknown_dtype(ctx):
    return header_edited(ctx, lambda h, name, body: h[name].__setitem__("dtype", "Q7"))


@hostile("checkpoint", 2, "rold train: {ckpt}/model.safetensors: key '{tensor}': TensorInvalidInfo: tensor '{tensor}' has 128 bytes, its dtype and shape need 256")
def checkpoint_safetensors_shape_disagrees_with_bytes(ctx):
    return header_edited(ctx, lambda h, name, body: h[name].__setitem__("shape", [s * 2 for s in h[name]["shape"]]))


@hostile("checkpoint", 2, "rold train: {ckpt}/model.safetensors: no model config in __metadata__ (key 'config')")
def checkpoint_model_config_missing(ctx):
    return header_edited(ctx, lambda h, name, body: h["__metadata__"].pop("config"))


@hostile("checkpoint", 2, 'rold train: {ckpt}/model.safetensors: offset {end}: MetadataIncompleteBuffer: tensors cover {covered} bytes but the buffer holds {held}')
def checkpoint_tensor_missing(ctx):
    def drop_last(h, name, body):
        begin, end = h.pop(sorted(k for k in h if k != "__metadata__")[-1])["data_offsets"]
        covered = len(body) - (end - begin)  # the error is at the end of what the tensors cover
        return {"covered": covered, "held": len(body), "end": 8 + len(json.dumps(h).encode()) + covered}
    return header_edited(ctx, drop_last)


def main():
    show = "--show" in sys.argv
    if show:
        sys.argv.remove("--show")
        a = sys.argv
        rold, work = a[a.index("--rold") + 1], a[a.index("--work") + 1]
        names = [n for n in a[a.index("--work") + 2:]] or list(TABLE)
        for name in names:
            try:
                run_case(Ctx(rold, work, name, show=True), name)
            except Exception as e:  # noqa: BLE001  (a listing: every case shown)
                print(f"{name}: the case itself failed: {e!r}")
        return 0
    return harness.main("hostile_test.py", lambda a: make_fixture(a.rold, os.path.join(a.work, "fixture")),
                        lambda a: Ctx(a.rold, a.work, a.case))


if __name__ == "__main__":
    sys.exit(main())
