#!/usr/bin/env python3
"""`rold ingest` end to end against an independent computation (issue #3).

  ingest_test.py --rold BIN --work DIR CASE     run one case (exit 0 = pass)
  ingest_test.py --rold BIN --work DIR --make-fixture
  ingest_test.py --list

Python standard library only. The script has its own writer of TFDS/RLDS datasets (CRC-32C
TFRecord framing, tf.train.Example protobuf encoding, features.json, dataset_info.json, as
shared/docs/formats.md sections 1-4 describe them) and writes two subsets in the real OXE
layout, one of each schema family:

* franka_pose (flat family, "..._converted_externally_to_rlds"): `steps/action` float32 [8] =
  absolute EE position in mm, EE quaternion xyzw, gripper width in m (0.08 = open); registry
  `absolute: true`, `quaternion_xyzw`, `scale` 0.001 on the positions, a continuous gripper
  with `close_is_positive: false`, range [0, 0.08]; splits train (2 shards) and test (1).
* google_dict (dict family, "Google-converted"): `steps/action/{world_vector, rotation_delta,
  gripper_closedness_action, terminate_episode}`, Euler deltas, a relative gripper
  (+close/-open/0), the instruction in `observation/natural_language_instruction`; the
  registry lists the keys in another order (gripper first) so that `index` is not identity.

Values are seeded smooth pseudo-random trajectories (roll near pi, so the absolute Euler
angles wrap; quaternion sign flips between steps), outliers in one dimension (clipping),
one episode with a NaN action and one shorter than min_steps in each subset. No camera
views (docs/registry.md: `views` default none), so no JPEG is needed.

The expected unified 7-D actions and masks are computed here from docs/registry.md alone, in
plain Python floats, and compared value by value with what rold stored, read back with the
project's independent decoder tfrecord_decode.py (never with rold). The normalization
section of the manifest is compared with exact percentiles of these values. Corruptions of
the independent input check the documented errors (docs/ingest.md "Errors") and that a
finished output directory is never touched by a refused or failing re-run.
"""
import json
import math
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import tfrecord_decode as td  # noqa: E402  (reader of rold's output only)
import harness  # noqa: E402
from harness import Failure, case, check, snapshot  # noqa: E402

REL_TOL, ABS_TOL = 1e-5, 1e-6  # float32 storage of the unified action
MIN_STEPS = 8

# ---- TFRecord writer: masked framing, formats.md 1 ----------------------------------------------


# The CRC is the one of the project's independent decoder (tfrecord_decode.py: its own table
# from the polynomial, checked there against formats.md's vectors); the framing is written here.
crc32c = td.crc32c


def masked_crc(data):
    return td.mask(td.crc32c(data))


# formats.md 1.2 test vectors and the worked record.
assert crc32c(bytes(32)) == 0x8A9136AA and crc32c(b"\xff" * 32) == 0x62A8AB43
assert crc32c(bytes(range(32))) == 0x46DD794E and crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C


def tfrecord(payload):
    n = struct.pack("<Q", len(payload))
    return n + struct.pack("<I", masked_crc(n)) + payload + struct.pack("<I", masked_crc(payload))


assert tfrecord(b"hello").hex() == "0500000000000000eab2043e68656c6c6fbb1f1c19"

# ---- protobuf wire encoding of tf.train.Example, formats.md 2 ---------------------------------


def varint(n):
    if n < 0:
        n += 1 << 64  # two's complement: 10 bytes
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def field(number, payload):
    """A length-delimited field (wire type 2)."""
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def feature(kind, values):
    if kind == "float":
        return field(2, field(1, struct.pack(f"<{len(values)}f", *values)) if values else b"")
    if kind == "int64":
        return field(3, field(1, b"".join(varint(int(v)) for v in values)) if values else b"")
    return field(1, b"".join(field(1, v) for v in values))


def example(feats, rng):
    """feats {key: (kind, values)}; map entries in a shuffled order (the order is unspecified)."""
    keys = sorted(feats)
    rng.shuffle(keys)
    entries = b"".join(field(1, field(1, k.encode()) + field(2, feature(*feats[k]))) for k in keys)
    return field(1, entries)


assert feature("float", [1.0, 2.0]).hex() == "120a0a080000803f00000040"
assert feature("int64", [-1]).hex() == "1a0c0a0affffffffffffffffff01"
assert feature("bytes", [b"ab", b"c"]).hex() == "0a070a0261620a0163"
assert example({"steps/is_first": ("int64", [1, 0])}, random.Random(0)).hex() == \
    "0a1a0a180a0e73746570732f69735f666972737412061a040a020100"

# ---- TFDS dataset directories, formats.md 3 ----------------------------------------------------

CLS = "tensorflow_datasets.core.features."


class Leaf:
    """One features.json leaf: kind tensor|scalar|text, dtype, per-step shape."""

    def __init__(self, key, kind, dtype="float32", shape=(), desc=""):
        self.key, self.kind, self.dtype, self.shape, self.desc = key, kind, dtype, tuple(shape), desc

    def json(self):
        if self.kind == "text":
            return {"pythonClassName": CLS + "text_feature.Text", "text": {}, "description": self.desc}
        cls = "scalar.Scalar" if self.kind == "scalar" else "tensor_feature.Tensor"
        shape = {"dimensions": [str(d) for d in self.shape]} if self.shape else {}
        return {"pythonClassName": CLS + cls, "tensor": {"shape": shape, "dtype": self.dtype, "encoding": "none"},
                "description": self.desc}

    def list_kind(self):
        if self.kind == "text" or self.dtype == "string":
            return "bytes"
        return "float" if self.dtype.startswith("float") else "int64"


def features_json(leaves):
    """The proto3-JSON FeaturesDict with `steps` a Dataset (sequence of length -1)."""
    def fdict(features):
        return {"pythonClassName": CLS + "features_dict.FeaturesDict", "featuresDict": {"features": features}}

    def insert(tree, parts, leaf):
        if len(parts) == 1:
            tree[parts[0]] = leaf.json()
        else:
            insert(tree.setdefault(parts[0], {}), parts[1:], leaf)

    def build(tree):
        return {k: (v if "pythonClassName" in v else fdict(build(v))) for k, v in tree.items()}

    steps, top = {}, {}
    for leaf in leaves:
        parts = leaf.key.split("/")
        if parts[0] == "steps":
            insert(steps, parts[1:], leaf)
        else:
            insert(top, parts, leaf)
    root = build(top)
    root["steps"] = {"pythonClassName": CLS + "dataset_feature.Dataset",
                     "sequence": {"feature": fdict(build(steps)), "length": "-1"}}
    return fdict(root)


def encode_episode(leaves, ep, rng):
    """ep {leaf key: per-step list (steps/*) or one value}; one serialized tf.train.Example."""
    feats = {}
    for leaf in leaves:
        v = ep[leaf.key]
        per_step = v if leaf.key.startswith("steps/") else [v]
        flat = []
        for x in per_step:
            flat.extend(x if isinstance(x, (list, tuple)) else [x])
        if leaf.list_kind() == "bytes":
            flat = [x.encode() if isinstance(x, str) else x for x in flat]
        elif leaf.list_kind() == "int64":
            flat = [int(x) for x in flat]
        feats[leaf.key] = (leaf.list_kind(), flat)
    return example(feats, rng)


def shard_name(name, split, i, n):
    return f"{name}-{split}.tfrecord-{i:05d}-of-{n:05d}"


def write_dataset(root, name, version, leaves, splits, seed):
    """splits {split: [[episode, ...] per shard]} -> <root>/<name>/<version>/; returns
    {(shard file relative to root, record index): (episode, record offset)}."""
    d = os.path.join(root, name, version)
    os.makedirs(d, exist_ok=True)
    rng = random.Random(seed)
    with open(os.path.join(d, "features.json"), "w") as f:
        json.dump(features_json(leaves), f, indent=4)
    where, info_splits = {}, []
    for split, shards in splits.items():
        total = 0
        for i, eps in enumerate(shards):
            rel = os.path.join(name, version, shard_name(name, split, i, len(shards)))
            data = bytearray()
            for k, ep in enumerate(eps):
                where[(rel, k)] = (ep, len(data))
                data += tfrecord(encode_episode(leaves, ep, rng))
            with open(os.path.join(root, rel), "wb") as f:
                f.write(data)
            total += len(data)
        info_splits.append({"filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}", "name": split,
                            "numBytes": str(total), "shardLengths": [str(len(eps)) for eps in shards]})
    info = {"citation": "independent test data", "description": f"{name}: written by tests/cli/ingest_test.py",
            "fileFormat": "tfrecord", "location": {"urls": ["https://example.invalid/" + name]},
            "moduleName": "rlds_dataset_mod.multithreaded_adhoc_tfds_builder", "name": name,
            "releaseNotes": {version: "Initial release."}, "splits": info_splits, "version": version}
    with open(os.path.join(d, "dataset_info.json"), "w") as f:
        json.dump(info, f, indent=2)
    return where

# ---- the two independent subsets ---------------------------------------------------------------


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def smooth(rng, T, amp, base=0.0):
    """A smooth pseudo-random signal: three sinusoids of random frequency and phase."""
    parts = [(amp * rng.uniform(0.3, 1.0), rng.uniform(0.05, 0.45), rng.uniform(0, 2 * math.pi)) for _ in range(3)]
    return [base + sum(a * math.sin(w * t + p) for a, w, p in parts) / 2 for t in range(T)]


def quat_xyzw(roll, pitch, yaw):
    """The unit quaternion of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy]


TEXTS = ["pick up the red block", "open the top drawer", "put the sponge in the bowl", "push the can to the left"]

FLAT = "indep_franka_pose_converted_externally_to_rlds"
FLAT_LEAVES = [
    Leaf("steps/action", "tensor", "float32", [8],
         "[3x EE position (mm), 4x EE orientation quaternion (xyzw), 1x gripper width (m, 0.08 = open)]"),
    Leaf("steps/observation/state", "tensor", "float32", [8], "[7x joint angles, 1x gripper width]"),
    Leaf("steps/reward", "scalar", "float32", (), "Reward if provided, 1 on final step for demos."),
    Leaf("steps/discount", "scalar", "float32", (), "Discount if provided, default to 1."),
    Leaf("steps/is_first", "scalar", "bool", (), "True on first step of the episode."),
    Leaf("steps/is_last", "scalar", "bool", (), "True on last step of the episode."),
    Leaf("steps/is_terminal", "scalar", "bool", (), "True on last step of the episode if it is a terminal step."),
    Leaf("steps/language_instruction", "text", desc="Language Instruction."),
    Leaf("steps/language_embedding", "tensor", "float32", [16], "Kona language embedding."),
    Leaf("episode_metadata/file_path", "text", desc="Path to the original data file."),
]
FLAT_NAN = (4, 6, 0)  # episode, step, source dimension holding a NaN
FLAT_SHORT = 7        # the episode with fewer than MIN_STEPS steps


def rlds_flags(T, ep):
    ep["steps/is_first"] = [t == 0 for t in range(T)]
    ep["steps/is_last"] = [t == T - 1 for t in range(T)]
    ep["steps/is_terminal"] = [t == T - 1 for t in range(T)]
    ep["steps/reward"] = [1.0 if t == T - 1 else 0.0 for t in range(T)]


def flat_episode(e):
    rng = random.Random(1000 + e)
    T = 5 if e == FLAT_SHORT else rng.randint(12, 30)
    x, y, z = smooth(rng, T, 80, 450), smooth(rng, T, 120), smooth(rng, T, 60, 250)
    roll, pitch, yaw = smooth(rng, T, 0.25, math.pi - 0.1), smooth(rng, T, 0.3), smooth(rng, T, 0.8, 0.4 * e - 1.5)
    width = smooth(rng, T, 0.075, 0.04)
    action = []
    for t in range(T):
        q = quat_xyzw(roll[t], pitch[t], yaw[t])
        if rng.random() < 0.3:
            q = [-c for c in q]  # q and -q are the same rotation; real data flips hemispheres
        w = min(max(width[t], 0.0005), 0.0795)
        if abs(w - 0.04) < 1e-4:
            w += 3e-4
        action.append([f32(v) for v in [x[t], y[t], z[t], *q, w]])
    if e == FLAT_NAN[0]:
        action[FLAT_NAN[1]][FLAT_NAN[2]] = float("nan")
    text = TEXTS[e % len(TEXTS)]
    ep = {"steps/action": action,
          "steps/observation/state": [[f32(rng.uniform(-2, 2)) for _ in range(7)] + [action[t][7]] for t in range(T)],
          "steps/discount": [1.0] * T, "steps/language_instruction": [text] * T,
          "steps/language_embedding": [[f32(rng.gauss(0, 0.2)) for _ in range(16)]] * T,
          "episode_metadata/file_path": f"/data/raw/franka/episode_{e:03d}.h5"}
    rlds_flags(T, ep)
    ep["_e"] = e  # the episode's number, for this script only (not a leaf)
    return ep


DICT = "indep_google_dict"
DICT_LEAVES = [
    Leaf("steps/action/world_vector", "tensor", "float32", [3], "Delta change in XYZ."),
    Leaf("steps/action/rotation_delta", "tensor", "float32", [3], "Delta change in roll, pitch, yaw."),
    Leaf("steps/action/gripper_closedness_action", "tensor", "float32", [1],
         "1 if close gripper, -1 if open gripper, 0 if no change."),
    Leaf("steps/action/terminate_episode", "tensor", "int32", [3]),
    Leaf("steps/observation/natural_language_instruction", "tensor", "string", ()),
    Leaf("steps/observation/natural_language_embedding", "tensor", "float32", [16]),
    Leaf("steps/observation/base_pose_tool_reached", "tensor", "float32", [7]),
    Leaf("steps/reward", "scalar", "float32"),
    Leaf("steps/is_first", "tensor", "bool"),
    Leaf("steps/is_last", "tensor", "bool"),
    Leaf("steps/is_terminal", "tensor", "bool"),
]
DICT_NAN = (2, 5, "steps/action/rotation_delta", 1)
DICT_SHORT = 6
DICT_OUTLIERS = {0: (3, 0.35), 3: (9, -0.31), 5: (0, 0.42)}  # episode: (step, world_vector y)


def dict_episode(e):
    rng = random.Random(2000 + e)
    T = 6 if e == DICT_SHORT else rng.randint(12, 30)
    wv = [smooth(rng, T, 0.02) for _ in range(3)]
    rd = [[0.0] * T] + [smooth(rng, T, 0.06) for _ in range(2)]  # roll never moves: a constant dimension
    grip = []
    for t in range(T):
        if rng.random() < 0.2:
            grip.append(rng.choice([1.0, -1.0, 0.6, -0.7, 0.15, -0.12, 0.09, -0.08]))
        else:
            grip.append(f32(rng.uniform(-0.05, 0.05)))
    ep = {"steps/action/world_vector": [[f32(wv[d][t]) for d in range(3)] for t in range(T)],
          "steps/action/rotation_delta": [[f32(rd[d][t]) for d in range(3)] for t in range(T)],
          "steps/action/gripper_closedness_action": [[g] for g in grip],
          "steps/action/terminate_episode": [[1, 0, 0] if t == T - 1 else [0, 1, 0] for t in range(T)],
          "steps/observation/natural_language_instruction": [TEXTS[(e + 1) % len(TEXTS)]] * T,
          "steps/observation/natural_language_embedding": [[f32(rng.gauss(0, 0.2)) for _ in range(16)]] * T,
          "steps/observation/base_pose_tool_reached": [[f32(rng.uniform(-1, 1)) for _ in range(7)] for _ in range(T)]}
    if e in DICT_OUTLIERS:
        t, v = DICT_OUTLIERS[e]
        ep["steps/action/world_vector"][t][1] = f32(v)
    if e == DICT_NAN[0]:
        ep[DICT_NAN[2]][DICT_NAN[1]][DICT_NAN[3]] = float("nan")
    rlds_flags(T, ep)
    ep["_e"] = e
    return ep


def write_sources(root):
    """Both datasets under root; returns {subset: {(source file, record index): episode}}."""
    flat = [flat_episode(e) for e in range(10)]
    dct = [dict_episode(e) for e in range(9)]
    w1 = write_dataset(root, FLAT, "0.1.0", FLAT_LEAVES, {"train": [flat[0:4], flat[4:8]], "test": [flat[8:10]]}, 7)
    w2 = write_dataset(root, DICT, "0.1.0", DICT_LEAVES, {"train": [dct[0:3], dct[3:6], dct[6:9]]}, 8)
    return {"franka_pose": w1, "google_dict": w2}


REGISTRY = f"""\
# Written by tests/cli/ingest_test.py for its independent datasets (docs/registry.md).
version: 1
defaults:
  image_encoder: none
  text_encoder: hashed:32
  low_quantile: 0.01
  high_quantile: 0.99
  checks: {{min_steps: {MIN_STEPS}, max_clipped_share: 0.2}}
subsets:
  franka_pose:
    dataset: {FLAT}
    embodiment: franka
    # [3 EE position (mm), 4 quaternion xyzw, gripper width]: absolute pose -> delta, mm -> m.
    action: {{keys: [action], index: [0, 1, 2, null, null, null, 7], rotation: quaternion_xyzw,
             rotation_offset: 3, absolute: true, scale: [0.001, 0.001, 0.001, 1, 1, 1]}}
    gripper: {{kind: continuous, close_is_positive: false, range: [0, 0.08]}}
    instruction: language_instruction
    state: [observation/state]
  google_dict:
    dataset: {DICT}
    embodiment: google_robot
    action: {{keys: [action/gripper_closedness_action, action/world_vector, action/rotation_delta],
             index: [1, 2, 3, 4, 5, 6, 0], rotation: euler}}
    gripper: {{kind: relative, close_is_positive: true, threshold: 0.1}}
    instruction: observation/natural_language_instruction
"""

# The registry entries as this script reads docs/registry.md (the expected-value side).
SPEC = {
    "franka_pose": {"keys": ["steps/action"], "index": [0, 1, 2, None, None, None, 7], "rotation": "quaternion_xyzw",
                    "rotation_offset": 3, "absolute": True, "scale": [0.001, 0.001, 0.001, 1, 1, 1],
                    "gripper": {"kind": "continuous", "close_is_positive": False, "range": (0.0, 0.08)},
                    "instruction": "steps/language_instruction", "state": ["steps/observation/state"],
                    "nan": FLAT_NAN[0], "short": FLAT_SHORT},
    "google_dict": {"keys": ["steps/action/gripper_closedness_action", "steps/action/world_vector",
                             "steps/action/rotation_delta"], "index": [1, 2, 3, 4, 5, 6, 0], "rotation": "euler",
                    "rotation_offset": None, "absolute": False, "scale": [1] * 6,
                    "gripper": {"kind": "relative", "close_is_positive": True, "threshold": 0.1},
                    "instruction": "steps/observation/natural_language_instruction", "state": [],
                    "nan": DICT_NAN[0], "short": DICT_SHORT},
}

# ---- the independent computation, from docs/registry.md ----------------------------------------
# "Target: [dx, dy, dz, droll, dpitch, dyaw, gripper] plus a mask of real dimensions."


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def euler_to_matrix(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (registry.md, `rotation: euler`)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    rz = [[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]
    ry = [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]
    rx = [[1, 0, 0], [0, cr, -sr], [0, sr, cr]]
    return matmul(rz, matmul(ry, rx))


def matrix_to_euler(m):
    """(roll, pitch, yaw) with m = Rz(yaw) Ry(pitch) Rx(roll), pitch in [-pi/2, pi/2]."""
    pitch = math.atan2(-m[2][0], math.hypot(m[0][0], m[1][0]))
    return math.atan2(m[2][1], m[2][2]), pitch, math.atan2(m[1][0], m[0][0])


def quat_to_matrix(x, y, z, w):
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


def source_action(spec, ep):
    """The declared keys concatenated per step: the source action of D dimensions."""
    T = len(ep[spec["keys"][0]])
    return [[v for k in spec["keys"] for v in ep[k][t]] for t in range(T)]


def gripper_values(g, raw):
    """+1 = close, -1 = open (registry.md `gripper`)."""
    if g["kind"] == "relative":
        thr, state, out = g.get("threshold", 0.1), -1.0, []  # open before any command
        for v in raw:
            if abs(v) > thr:  # |v| <= threshold means no change
                state = 1.0 if (v > 0) == g["close_is_positive"] else -1.0
            out.append(state)
        return out
    lo, hi = g.get("range", (0.0, 1.0))
    thr = g.get("threshold", (lo + hi) / 2)  # default: the middle of range
    return [1.0 if (v > thr) == g["close_is_positive"] else -1.0 for v in raw]


def expected_unified(spec, ep):
    """[(action[7], mask[7]) per step] of one episode, in plain Python floats."""
    src = source_action(spec, ep)
    T, idx, off = len(src), spec["index"], spec["rotation_offset"]
    mask = [1 if idx[k] is not None else 0 for k in range(7)]
    if off is not None:
        mask[3:6] = [1, 1, 1]
    pos = [[s[idx[k]] if idx[k] is not None else 0.0 for k in range(3)] for s in src]
    if spec["rotation"] == "euler":
        angles = [[s[idx[k]] if idx[k] is not None else 0.0 for k in range(3, 6)] for s in src]
        rot = [euler_to_matrix(*a) for a in angles]
    elif spec["rotation"] == "quaternion_xyzw":
        rot = [quat_to_matrix(*s[off:off + 4]) for s in src]
        angles = [list(matrix_to_euler(r)) for r in rot]
    else:
        raise AssertionError(spec["rotation"])
    motion = []
    for t in range(T):
        if not spec["absolute"]:
            motion.append(pos[t] + angles[t])
        elif t + 1 < T:  # delta_t = pose_{t+1} - pose_t, rotation R_{t+1} R_t^T as Euler angles
            d = [pos[t + 1][k] - pos[t][k] for k in range(3)]
            motion.append(d + list(matrix_to_euler(matmul(rot[t + 1], transpose(rot[t])))))
        else:  # "the last step has no successor and gets zero motion"
            motion.append([0.0] * 6)
    motion = [[m[k] * spec["scale"][k] if mask[k] else 0.0 for k in range(6)] for m in motion]
    if idx[6] is not None:
        grip = gripper_values(spec["gripper"], [s[idx[6]] for s in src])
    else:
        grip = [0.0] * T
    return [(motion[t] + [grip[t]], mask) for t in range(T)]


def close(a, b):
    return abs(a - b) <= ABS_TOL + REL_TOL * abs(b)


def dropped_reason(spec, e_index):
    return {spec["nan"]: "non_finite_action", spec["short"]: "too_short"}.get(e_index)


DIMS = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]

# ---- running rold, reading its output with the independent decoder ------------------------------


class Ctx:
    def __init__(self, rold, work, name):
        self.rold = rold
        self.fixture = os.path.join(work, "fixture")
        self.work = os.path.join(work, name)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        if not os.path.exists(os.path.join(self.fixture, "out", "manifest.json")):
            make_fixture(rold, self.fixture)
        self.registry = os.path.join(self.fixture, "registry.yaml")

    def run(self, *args, rc=None):
        return harness.run_rold(self.rold, *args, rc=rc)

    def ingest(self, inp, out, *flags, rc=None, registry=None):
        return self.run("ingest", "--registry", registry or self.registry, "--input", inp, "--output", out,
                        "--workers", "2", "--quiet", *flags, rc=rc)

    def sources(self, name="in"):
        """A fresh copy of the independent datasets and where every episode is."""
        d = os.path.join(self.work, name)
        shutil.rmtree(d, ignore_errors=True)
        os.makedirs(d)
        return d, write_sources(d)

    def finished_output(self):
        """Fresh sources ingested into work/out: (input, where every episode is, out, snapshot of out)."""
        inp, where = self.sources()
        out = os.path.join(self.work, "out")
        self.ingest(inp, out, rc=0)
        return inp, where, out, snapshot(out)


def make_fixture(rold, where):
    """The independent datasets, their registry and one clean ingest of them."""
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, "in"))
    write_sources(os.path.join(tmp, "in"))
    with open(os.path.join(tmp, "registry.yaml"), "w") as f:
        f.write(REGISTRY)
    p = subprocess.run([rold, "ingest", "--registry", os.path.join(tmp, "registry.yaml"), "--input",
                        os.path.join(tmp, "in"), "--output", os.path.join(tmp, "out"), "--workers", "2", "--quiet"],
                       capture_output=True, text=True, timeout=120)
    check(p.returncode == 0, f"rold ingest of the independent datasets exited {p.returncode}: {p.stderr[-2000:]}")
    shutil.rmtree(where, ignore_errors=True)
    os.replace(tmp, where)


def read_output(out):
    """{(subset, k): Example} of a shard set, by tfrecord_decode.py; no problem allowed."""
    found = {}
    _, problems = td.decode_set(out, on_record=lambda s, k, f, o, ex: found.__setitem__((s, k), ex))
    check(problems == [], f"the independent decoder finds problems in {out}: {[str(p) for p in problems]}")
    return found


def load_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


# ---- the comparisons --------------------------------------------------------------------------


def compare_subset(found, subset, where, lost=()):
    """Every stored episode of `subset` against the independent values, value by value.
    `lost` = (source file, record index) that a corruption removed. Returns the kept unified
    actions [[7 floats] per step of every kept episode]."""
    spec = SPEC[subset]
    seen, kept = set(), []
    last_index = {}
    for (s, k) in sorted(found):
        if s != subset:
            continue
        ex = found[(s, k)]
        src = ex["episode_metadata/source_file"][1][0].decode()
        i = ex["episode_metadata/source_episode_index"][1][0]
        at = f"{subset} episode {k} (source {src} record {i})"
        check((src, i) in where, f"{at}: no such source record")
        check((src, i) not in seen, f"{at}: stored twice")
        check(i > last_index.get(src, -1), f"{at}: records of one source file out of order")
        seen.add((src, i))
        last_index[src] = i
        ep, _ = where[(src, i)]
        check(dropped_reason(spec, ep["_e"]) is None, f"{at}: the episode should have been dropped "
                                                       f"({dropped_reason(spec, ep['_e'])})")
        want = expected_unified(spec, ep)
        T = len(want)
        check(ex["episode_metadata/num_steps"][1] == [T], f"{at}: num_steps {ex['episode_metadata/num_steps'][1]}, source has {T}")
        act, mask = ex["steps/action"][1], ex["steps/action_mask"][1]
        check(len(act) == 7 * T and len(mask) == 7 * T, f"{at}: {len(act)} action values for {T} steps")
        for t in range(T):
            for d in range(7):
                got, exp = act[7 * t + d], want[t][0][d]
                check(close(got, exp), f"{at} step {t} {DIMS[d]}: stored {got!r}, independent {exp!r}")
                check(mask[7 * t + d] == want[t][1][d], f"{at} step {t} {DIMS[d]}: mask {mask[7 * t + d]}, "
                                                        f"independent {want[t][1][d]}")
        texts = [x.decode() for x in ex["steps/language_instruction"][1]]
        check(texts == ep[spec["instruction"]], f"{at}: instruction {texts[:1]}, source {ep[spec['instruction']][:1]}")
        if spec["state"]:
            state = [v for t in range(T) for key in spec["state"] for v in ep[key][t]]
            check(ex["steps/observation/state"][1] == state, f"{at}: observation/state differs from the source")
        kept.extend(w[0] for w in want)
    expected = {key for key, (ep, _) in where.items() if dropped_reason(spec, ep["_e"]) is None} - set(lost)
    check(seen == expected, f"{subset}: stored {sorted(seen)}\nexpected {sorted(expected)}")
    return kept


def check_drops(report_subset, subset, where, extra=None):
    """drops and their examples: exactly the NaN and the short episode (plus `extra`
    {reason: count}), each example naming the source file, record offset and index."""
    spec = SPEC[subset]
    want = {"non_finite_action": 1, "too_short": 1}
    want.update(extra or {})
    check(report_subset["drops"] == want, f"{subset}: drops {report_subset['drops']}, expected {want}")
    for key, (ep, offset) in where.items():
        reason = dropped_reason(spec, ep["_e"])
        if reason is None:
            continue
        ex = [x for x in report_subset["examples"] if x["reason"] == reason]
        check(len(ex) == 1, f"{subset}: examples for {reason}: {ex}")
        got = (ex[0]["file"], ex[0]["episode_index"], ex[0]["offset"])
        check(got == (key[0], key[1], offset), f"{subset}: {reason} example names {got}, the episode is at "
                                               f"{(key[0], key[1], offset)}")
        if reason == "non_finite_action":
            step = FLAT_NAN[1] if subset == "franka_pose" else DICT_NAN[1]
            leaf = spec["keys"][0] if subset == "franka_pose" else DICT_NAN[2]
            check(ex[0].get("key") == leaf and f"step {step}" in ex[0]["message"],
                  f"{subset}: non_finite_action example {ex[0]}, expected key {leaf} and step {step}")
    n_in, n_out = len(where) - sum((extra or {}).values()), sum(1 for ep, _ in where.values() if dropped_reason(spec, ep["_e"]) is None)
    if not extra:
        check((report_subset["episodes_in"], report_subset["episodes_out"]) == (len(where), n_out),
              f"{subset}: episodes in/out {report_subset['episodes_in']}/{report_subset['episodes_out']}, "
              f"expected {len(where)}/{n_out}")
        steps = sum(len(ep["steps/is_first"]) for ep, _ in where.values())
        check(report_subset["steps_in"] == steps, f"{subset}: steps_in {report_subset['steps_in']}, sources hold {steps}")
    check(n_in >= 0 and report_subset["excluded"] is False, f"{subset}: excluded {report_subset}")


def percentile_window(sorted_vals, q):
    """Values at ranks q - 0.1% and q + 0.1% (docs/ingest.md: 'well within 0.1 percentile rank')."""
    n = len(sorted_vals)
    lo = sorted_vals[max(0, math.floor((q - 0.001) * (n - 1)))]
    hi = sorted_vals[min(n - 1, math.ceil((q + 0.001) * (n - 1)))]
    return lo, hi


def normalized(x, low, high):
    """docs/ingest.md: clip to [low, high], 2 (x - low) / (high - low) - 1."""
    return 2 * (min(max(x, low), high) - low) / (high - low) - 1


def check_normalization(manifest, subset, kept):
    """The manifest's normalization section against the independent values `kept`.

    Checked: count, min, max, mean, std per dimension; `real` (false exactly for absent or
    constant dimensions); the 1st/99th percentile bounds within 0.1 percentile rank of the
    exact percentiles; the clipped share = our count of values outside the manifest's bounds;
    the mapping as declared. The normalized values are computed here with the documented
    formula from the manifest's bounds: every one must lie in [-1, 1], exactly +-1 for the
    clipped values, the gripper must stay +-1 (its bounds must be -1 and 1), unreal dims 0.
    Not checked: rold's own normalize::Normalization::apply(). No command prints normalized
    actions (`rold inspect --episode` shows the stored, unnormalized ones), so the C++
    reader's arithmetic is only covered by tests/normalize/stats_test.cc."""
    sec = manifest["subsets"][subset]["sections"]["normalization"]
    spec = SPEC[subset]
    check(sec["mode"] == "pretrain" and sec["low_quantile"] == 0.01 and sec["high_quantile"] == 0.99,
          f"{subset}: mode/quantiles {sec['mode']} {sec['low_quantile']} {sec['high_quantile']}")
    check(sec["formula"] == "2 * (clip(x, low, high) - low) / (high - low) - 1", f"{subset}: formula {sec['formula']!r}")
    mp = sec["mapping"]
    check(mp["index"] == [-1 if i is None else i for i in spec["index"]] and mp["absolute"] == spec["absolute"]
          and mp["rotation"] == spec["rotation"] and mp["scale"] == [float(x) for x in spec["scale"]] + [1.0],
          f"{subset}: mapping {mp}")
    if spec["gripper"]["kind"] == "continuous":
        lo, hi = spec["gripper"]["range"]
        check(mp["gripper"]["threshold"] == (lo + hi) / 2, f"{subset}: gripper threshold {mp['gripper']}")
    dims = sec["dims"]
    check([d["name"] for d in dims] == DIMS, f"{subset}: dims {[d['name'] for d in dims]}")
    shares = manifest["subsets"][subset]["sections"]["filter_report"]["clipped_share"]
    for d in range(7):
        vals = sorted(v[d] for v in kept)
        n, dim, at = len(vals), dims[d], f"{subset} {DIMS[d]}"
        check(dim["count"] == n, f"{at}: count {dim['count']}, independent {n}")
        check(close(dim["min"], vals[0]) and close(dim["max"], vals[-1]),
              f"{at}: min/max {dim['min']}/{dim['max']}, independent {vals[0]}/{vals[-1]}")
        mean = sum(vals) / n
        var = sum((v - mean) ** 2 for v in vals)
        check(abs(dim["mean"] - mean) <= 1e-6 * max(1.0, abs(mean)) + 1e-7, f"{at}: mean {dim['mean']}, independent {mean}")
        stds = (math.sqrt(var / n), math.sqrt(var / (n - 1)))
        check(any(abs(dim["std"] - s) <= 1e-5 * s + 1e-7 for s in stds),
              f"{at}: std {dim['std']}, independent {stds[0]} (population) / {stds[1]} (sample)")
        real = vals[0] != vals[-1]
        check(dim["real"] == real, f"{at}: real {dim['real']}, independent {real} (min {vals[0]}, max {vals[-1]})")
        if not real:
            continue  # normalized to 0 and masked, whatever the bounds
        low, high = dim["low"], dim["high"]
        check(low < high, f"{at}: bounds {low} >= {high}")
        if d == 6:
            check((low, high) == (-1.0, 1.0), f"{at}: gripper bounds {low}/{high}, expected -1/1")
            check(all(normalized(x, low, high) == x for x in vals), f"{at}: the gripper does not stay +-1")
            continue
        for q, bound in ((0.01, low), (0.99, high)):
            a, b = percentile_window(vals, q)
            check(a - ABS_TOL <= bound <= b + ABS_TOL,
                  f"{at}: the {q} quantile bound is {bound!r}, the exact values at ranks {q - 0.001:.3f}/{q + 0.001:.3f} "
                  f"are {a!r}/{b!r}")
        strict = sum(1 for v in vals if v < low - ABS_TOL or v > high + ABS_TOL)
        loose = sum(1 for v in vals if v < low + ABS_TOL or v > high - ABS_TOL)
        for name, share in (("normalization", dim["clipped_share"]), ("filter_report", shares[d])):
            check(strict <= round(share * n) <= loose and abs(share * n - round(share * n)) < 1e-6,
                  f"{at}: {name} clipped share {share} = {share * n:.3f}/{n}, independent count {strict}..{loose}")
        for v in vals:
            y = normalized(v, low, high)
            check(-1.0 <= y <= 1.0, f"{at}: {v} normalizes to {y}")
            if v < low - ABS_TOL or v > high + ABS_TOL:
                check(abs(y) == 1.0, f"{at}: clipped value {v} normalizes to {y}")


def check_clean_output(ctx, out, where):
    """A clean ingest: verify, decode, every value, the drops, the normalization."""
    p = ctx.run("verify", out, rc=0)
    check(p.stderr == "", f"verify wrote to stderr: {p.stderr!r}")
    found = read_output(out)
    manifest = load_json(os.path.join(out, "manifest.json"))
    report = load_json(os.path.join(out, "report.json"))
    check(sorted(manifest["subsets"]) == sorted(SPEC), f"subsets {sorted(manifest['subsets'])}")
    kept = {}
    for subset in SPEC:
        kept[subset] = compare_subset(found, subset, where[subset])
        fr = manifest["subsets"][subset]["sections"]["filter_report"]
        check_drops(fr, subset, where[subset])
        rs = {k: v for k, v in report["subsets"][subset].items() if k != "seconds"}
        check(rs == fr, f"{subset}: report.json and the manifest's filter_report differ:\n{rs}\n{fr}")
    return manifest, kept


# ---- cases: the clean run ------------------------------------------------------------------------


@case
def actions_match_independent_computation(ctx):
    _, where = ctx.sources()
    out = os.path.join(ctx.fixture, "out")
    _, kept = check_clean_output(ctx, out, where)
    print(", ".join(f"{s}: {len(v)} steps x 7 values equal" for s, v in kept.items()))


@case
def normalization_matches_exact_percentiles(ctx):
    _, where = ctx.sources()
    out = os.path.join(ctx.fixture, "out")
    manifest, kept = check_clean_output(ctx, out, where)
    for subset in SPEC:
        check_normalization(manifest, subset, kept[subset])
    # The outliers of google_dict's dy are clipped: they lie beyond its 99th percentile bound.
    dy = manifest["subsets"]["google_dict"]["sections"]["normalization"]["dims"][1]
    for t, v in DICT_OUTLIERS.values():
        check(v > dy["high"] or v < dy["low"], f"outlier {v} lies inside the bounds {dy['low']}/{dy['high']}")


@case
def checks_fail_on_perturbations(ctx):
    """The comparisons above are not vacuous: a perturbed expectation or input fails them."""
    _, where = ctx.sources()
    out = os.path.join(ctx.fixture, "out")
    found = read_output(out)
    manifest = load_json(os.path.join(out, "manifest.json"))

    def fails(what, fn):
        try:
            fn()
        except Failure as e:
            print(f"perturbed ({what}): fails with: {str(e).splitlines()[0][:160]}")
            return str(e)
        raise Failure(f"{what}: the check passed, it must fail")

    # 1. The expectation with the gripper convention flipped.
    flipped = dict(SPEC["franka_pose"], gripper=dict(SPEC["franka_pose"]["gripper"], close_is_positive=True))
    saved = SPEC["franka_pose"]
    SPEC["franka_pose"] = flipped
    try:
        msg = fails("flipped gripper convention", lambda: compare_subset(found, "franka_pose", where["franka_pose"]))
    finally:
        SPEC["franka_pose"] = saved
    check("gripper" in msg, f"flipped gripper: {msg}")
    # 2. The expectation with the relative-to-absolute rotation order swapped (R_t^T R_{t+1}).
    global matmul
    orig = matmul
    matmul = lambda a, b: orig(b, a)  # noqa: E731
    try:
        msg = fails("swapped rotation product", lambda: compare_subset(found, "franka_pose", where["franka_pose"]))
    finally:
        matmul = orig
    # 3. One raw input value changed by 1e-4 (mm) that the expectation sees but rold did not.
    key = sorted(where["google_dict"])[0]
    ep = where["google_dict"][key][0]
    ep["steps/action/world_vector"][2][0] += 1e-4
    msg = fails("changed input value", lambda: compare_subset(found, "google_dict", where["google_dict"]))
    check("step 2 dx" in msg, f"changed input: {msg}")
    ep["steps/action/world_vector"][2][0] -= 1e-4
    # 4. The normalization checks with one step's dy value moved inside the outlier bounds.
    kept = compare_subset(found, "google_dict", where["google_dict"])
    moved = [list(v) for v in kept]
    i = max(range(len(moved)), key=lambda j: moved[j][1])
    moved[i][1] = 0.0
    fails("an outlier removed", lambda: check_normalization(manifest, "google_dict", moved))
    # 5. A percentile bound moved by one sorted value.
    m2 = json.loads(json.dumps(manifest))
    vals = sorted(v[0] for v in kept)
    m2["subsets"]["google_dict"]["sections"]["normalization"]["dims"][0]["low"] = vals[5]
    fails("a moved bound", lambda: check_normalization(m2, "google_dict", kept))
    print("all five perturbations are detected")


# ---- cases: damaged sources --------------------------------------------------------------------


def records_of(where, rel):
    """[(record index, offset)] of one source shard, from the writer's own bookkeeping."""
    return sorted((k, off) for (r, k), (_, off) in where.items() if r == rel)


def flip_bit(path, offset, bit):
    with open(path, "r+b") as f:
        f.seek(offset)
        b = f.read(1)[0]
        f.seek(offset)
        f.write(bytes([b ^ (1 << bit)]))


FLAT_TRAIN0 = os.path.join(FLAT, "0.1.0", shard_name(FLAT, "train", 0, 2))
DICT_TRAIN1 = os.path.join(DICT, "0.1.0", shard_name(DICT, "train", 1, 3))
DICT_TRAIN2 = os.path.join(DICT, "0.1.0", shard_name(DICT, "train", 2, 3))


def check_damaged_run(ctx, out, where, subset, rel, bad_index, bad_offset, what):
    """After a counted corrupt_record: the set verifies, the damaged record and the rest of its
    shard are gone and counted as dropped (in - out = drops), everything else still equals
    the independent values, the example names the file and the offset the TF reader reports (formats.md 1.3: the payload's offset o + 12
    for a payload checksum mismatch or a truncated payload)."""
    ctx.run("verify", out, rc=0)
    found = read_output(out)
    manifest = load_json(os.path.join(out, "manifest.json"))
    lost = [(rel, k) for k, _ in records_of(where[subset], rel) if k >= bad_index]
    for s in SPEC:
        compare_subset(found, s, where[s], lost=lost if s == subset else ())
    fr = manifest["subsets"][subset]["sections"]["filter_report"]
    ex = [x for x in fr["examples"] if x["reason"] == "corrupt_record"]
    check(len(ex) == 1, f"{subset}: {what}: corrupt_record examples {ex}")
    check(ex[0]["file"] == rel and ex[0]["offset"] == bad_offset,
          f"{subset}: {what}: the example names {ex[0]['file']} offset {ex[0]['offset']}, the damage is reported "
          f"at {rel} offset {bad_offset}")
    n_lost = len(lost)
    check(fr["drops"]["corrupt_record"] == n_lost and ex[0]["episodes_lost"] == n_lost,
          f"{subset}: {what}: {fr['drops']['corrupt_record']} corrupt_record drops, example says "
          f"{ex[0].get('episodes_lost')} lost, {n_lost} records are lost")
    check(fr["lost_episodes"] == n_lost, f"{subset}: {what}: lost_episodes {fr['lost_episodes']}, {n_lost} records "
                                          f"are lost (docs/ingest.md: corrupt_record is lost source data)")
    check(fr["episodes_in"] == fr["source_episodes"] and
          fr["episodes_in"] - fr["episodes_out"] == sum(fr["drops"].values()),
          f"{subset}: {what}: {fr['source_episodes']} source episodes, {fr['episodes_in']} in, "
          f"{fr['episodes_out']} out, drops {fr['drops']}: the lost episodes are not all accounted")
    others = {k: v for k, v in fr["drops"].items() if k != "corrupt_record"}
    check(others == {"non_finite_action": 1, "too_short": 1}, f"{subset}: {what}: other drops {others}")
    return fr, ex[0]


def check_loss_warning(p, subset, rel, offset, n_lost, allowed=False):
    """docs/ingest.md, "Lost source data": stderr ends with one WARNING line naming the loss
    and its first example (the file and the offset TF reports)."""
    lines = p.stderr.strip().splitlines()
    last = lines[-1] if lines else ""
    eps = "1 source episode" if n_lost == 1 else f"{n_lost} source episodes"
    start = f"rold ingest: WARNING: {eps} lost (first: {subset}, {rel} offset {offset}: "
    end = (f" [corrupt_record]); the shard set omits {'it' if n_lost == 1 else 'them'}; " +
           ("accepted (--allow-data-loss)" if allowed else "--allow-data-loss to accept"))
    check(last.startswith(start) and last.endswith(end),
          f"the last line on stderr is {last!r}, expected {start!r}...{end!r}")
    return last


@case
def corrupt_payload_bitflip_is_a_counted_drop(ctx):
    inp, where = ctx.sources()
    (k, off), = [r for r in records_of(where["franka_pose"], FLAT_TRAIN0) if r[0] == 1]
    flip_bit(os.path.join(inp, FLAT_TRAIN0), off + 12 + 57, 4)  # inside the payload of record 1
    out = os.path.join(ctx.work, "out")
    p = ctx.ingest(inp, out, rc=5)
    fr, ex = check_damaged_run(ctx, out, where, "franka_pose", FLAT_TRAIN0, 1, off + 12, "payload bit flip")
    check_loss_warning(p, "franka_pose", FLAT_TRAIN0, off + 12, fr["lost_episodes"])
    print(f"corrupt_record: {fr['drops']['corrupt_record']} counted, example: {ex['message']}")


@case
def truncated_shard_is_a_counted_drop(ctx):
    inp, where = ctx.sources()
    recs = records_of(where["google_dict"], DICT_TRAIN1)
    k, off = recs[-1]
    with open(os.path.join(inp, DICT_TRAIN1), "r+b") as f:
        f.truncate(off + 12 + 100)  # inside the last record's payload
    out = os.path.join(ctx.work, "out")
    p = ctx.ingest(inp, out, rc=5)
    fr, ex = check_damaged_run(ctx, out, where, "google_dict", DICT_TRAIN1, k, off + 12, "truncated shard")
    check_loss_warning(p, "google_dict", DICT_TRAIN1, off + 12, fr["lost_episodes"])
    print(f"corrupt_record: {fr['drops']['corrupt_record']} counted, example: {ex['message']}")


def shard_files(out):
    """{relative path: sha256} of a shard set's shards and indexes."""
    return {k: v for k, v in snapshot(out).items() if k.endswith((".tfrecord", ".index"))}


@case
def lost_data_exits_5_unless_allowed(ctx):
    """docs/ingest.md, "Lost source data": a damaged record exits 5 with a WARNING line; with
    --allow-data-loss the same shard set and report, the line, and exit 0; a finished output
    run again (it prints the stored report) still exits 5. Filtered drops alone exit 0."""
    fixture = load_json(os.path.join(ctx.fixture, "out", "report.json"))  # a NaN and a short episode per subset
    check(fixture["totals"]["lost_episodes"] == 0 and
          all(s["lost_episodes"] == 0 for s in fixture["subsets"].values()),
          f"filtered drops counted as lost: {[(n, s['lost_episodes']) for n, s in fixture['subsets'].items()]}")
    inp, where = ctx.sources()
    (k, off), = [r for r in records_of(where["google_dict"], DICT_TRAIN1) if r[0] == 1]
    flip_bit(os.path.join(inp, DICT_TRAIN1), off + 12 + 57, 2)  # record 1 of 3: it and record 2 are lost
    strict, allowed = os.path.join(ctx.work, "strict"), os.path.join(ctx.work, "allowed")
    p = ctx.ingest(inp, strict, rc=5)
    line = check_loss_warning(p, "google_dict", DICT_TRAIN1, off + 12, 2)
    check(any(l.startswith("google_dict ") and l.endswith("; 2 lost") for l in p.stdout.splitlines()),
          f"the summary's google_dict line does not say '2 lost': {p.stdout}")
    q = ctx.ingest(inp, allowed, "--allow-data-loss", rc=0)
    check_loss_warning(q, "google_dict", DICT_TRAIN1, off + 12, 2, allowed=True)
    ctx.run("verify", strict, rc=0)
    check(shard_files(strict) == shard_files(allowed), "--allow-data-loss changed the shard set")
    rs, ra = load_json(os.path.join(strict, "report.json")), load_json(os.path.join(allowed, "report.json"))
    strip = lambda subsets: {n: {k: v for k, v in s.items() if k != "seconds"} for n, s in subsets.items()}
    check(strip(rs["subsets"]) == strip(ra["subsets"]), "--allow-data-loss changed the report")
    check(rs["totals"]["lost_episodes"] == 2 and rs["subsets"]["google_dict"]["lost_episodes"] == 2 and
          rs["subsets"]["franka_pose"]["lost_episodes"] == 0, f"lost_episodes: {rs['totals']}")
    # The finished command run again: nothing to do, but the loss stands.
    r = ctx.ingest(inp, strict, rc=5)
    check(check_loss_warning(r, "google_dict", DICT_TRAIN1, off + 12, 2) == line, "the re-run's warning differs")
    ctx.ingest(inp, strict, "--allow-data-loss", rc=0)
    h = ctx.run("ingest", "--help", rc=0)
    check("--allow-data-loss" in h.stdout and "5 source data lost" in h.stdout,
          f"`rold ingest --help` does not document --allow-data-loss and exit 5: {h.stdout}")
    print(line)


def expect_whole_run_error(ctx, inp, rcs, names, what):
    out = os.path.join(ctx.work, "out")
    p = ctx.ingest(inp, out)
    check(p.returncode in rcs, f"{what}: exit {p.returncode}, expected {' or '.join(map(str, rcs))}\n{p.stderr[-1500:]}")
    check(names in p.stderr, f"{what}: the message does not name {names}: {p.stderr.strip()[-1500:]}")
    check(not os.path.exists(os.path.join(out, "manifest.json")), f"{what}: a manifest was written")
    return p.stderr.strip()


@case
def features_json_that_does_not_parse_is_a_whole_run_error(ctx):
    inp, _ = ctx.sources()
    path = os.path.join(inp, DICT, "0.1.0", "features.json")
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) // 2)
    msg = expect_whole_run_error(ctx, inp, (2,), os.path.join(DICT, "0.1.0", "features.json"), "features.json cut in half")
    print(msg.splitlines()[-1])


@case
def dataset_info_that_does_not_parse_is_a_whole_run_error(ctx):
    inp, _ = ctx.sources()
    path = os.path.join(inp, FLAT, "0.1.0", "dataset_info.json")
    with open(path) as f:
        text = f.read()
    with open(path, "w") as f:
        f.write(text.replace('"shardLengths": [', '"shardLengths": [,', 1))
    msg = expect_whole_run_error(ctx, inp, (2,), os.path.join(FLAT, "0.1.0", "dataset_info.json"),
                                 "dataset_info.json with a stray comma")
    print(msg.splitlines()[-1])


@case
def missing_listed_shard_is_a_whole_run_error(ctx):
    inp, _ = ctx.sources()
    os.remove(os.path.join(inp, DICT_TRAIN2))
    # docs/ingest.md: a whole-run error, exit 2 or 3 (rold's exit codes: 3 = missing file).
    msg = expect_whole_run_error(ctx, inp, (2, 3), os.path.basename(DICT_TRAIN2), "a listed shard removed")
    print(msg.splitlines()[-1])


# ---- cases: a finished output is never corrupted -----------------------------------------------


@case
def finished_output_survives_changed_and_damaged_inputs(ctx):
    inp, where, out, first = ctx.finished_output()

    def unchanged(what):
        check(snapshot(out) == first, f"{what}: the finished output changed")
        ctx.run("verify", out, rc=0)

    # A changed input (one more step in one episode: a valid, different dataset) is refused.
    changed, _ = ctx.sources("changed")
    dct = [dict_episode(e) for e in range(9)]
    for key in [k for k in dct[4] if k.startswith("steps/")]:
        dct[4][key].append(dct[4][key][-1])
    shutil.rmtree(os.path.join(changed, DICT))
    write_dataset(changed, DICT, "0.1.0", DICT_LEAVES, {"train": [dct[0:3], dct[3:6], dct[6:9]]}, 8)
    p = ctx.ingest(changed, out)
    check(p.returncode in (2, 3) and "choose a new --output" in p.stderr and "manifest.json" in p.stderr,
          f"a changed input: exit {p.returncode}, stderr {p.stderr.strip()[-800:]}")
    unchanged("a changed input")
    # A different registry is refused.
    reg = os.path.join(ctx.work, "registry.yaml")
    with open(reg, "w") as f:
        f.write(REGISTRY.replace(f"min_steps: {MIN_STEPS}", f"min_steps: {MIN_STEPS + 1}"))
    p = ctx.ingest(inp, out, registry=reg)
    check(p.returncode in (2, 3) and "choose a new --output" in p.stderr, f"another registry: exit {p.returncode}, {p.stderr[-800:]}")
    unchanged("another registry")
    # Inputs that cannot be read: a features.json that does not parse, a missing shard.
    broken, _ = ctx.sources("broken")
    with open(os.path.join(broken, FLAT, "0.1.0", "features.json"), "w") as f:
        f.write("{\"featuresDict\": ")
    p = ctx.ingest(broken, out)
    check(p.returncode == 2, f"broken features.json over a finished output: exit {p.returncode}")
    unchanged("a broken features.json")
    os.remove(os.path.join(inp, DICT_TRAIN2))
    p = ctx.ingest(inp, out)
    check(p.returncode in (2, 3), f"a missing shard over a finished output: exit {p.returncode}")
    unchanged("a missing shard")
    check_clean_output(ctx, out, where)


# Both found by this script at 99bc2ce and fixed since: a re-run of a finished ingest rewrote
# manifest.json (created_at, seal) and report.json; the fingerprint held each source file's
# name and size only, so a same-size change of the input was not refused (now also its mtime).


@case
def rerun_of_finished_ingest_changes_nothing(ctx):
    """docs/ingest.md: 'Running a finished command again changes nothing.'"""
    inp, _, out, first = ctx.finished_output()
    ctx.ingest(inp, out, rc=0)
    now = snapshot(out)
    ctx.run("verify", out, rc=0)
    changed = sorted(k for k in set(first) | set(now) if first.get(k) != now.get(k))
    check(changed == [], f"re-running the finished ingest rewrote {changed} (docs/ingest.md: 'Running a finished "
                         f"command again changes nothing')")


def shard_files(out):
    """{relative path: bytes} of a shard set's .tfrecord and .index files."""
    return {k: v for k, v in snapshot(out).items() if k.endswith((".tfrecord", ".index"))}


@case
def merge_of_separate_ingests_equals_one_run(ctx):
    """`rold merge A B -o C` (docs/ingest.md "Merging shard sets"): the two subsets ingested
    apart and merged are the shard set of one ingest of both: the same files byte for byte
    (disjoint subsets keep their shard names), the same normalization and filter report, the
    same episodes by the independent decoder; bad inputs exit with their code, writing nothing."""
    inp, where = ctx.sources()
    one = os.path.join(ctx.work, "one")
    ctx.ingest(inp, one, rc=0)
    parts = {}
    for name, dataset in (("a", FLAT), ("b", DICT)):
        d = os.path.join(ctx.work, "in_" + name)
        shutil.copytree(os.path.join(inp, dataset), os.path.join(d, dataset))
        parts[name] = os.path.join(ctx.work, name)
        ctx.ingest(d, parts[name], rc=0)
    merged = os.path.join(ctx.work, "merged")
    p = ctx.run("merge", parts["a"], parts["b"], "-o", merged, "--quiet", rc=0)
    check("report: " + merged + "/report.json" in p.stdout, f"merge's summary: {p.stdout!r}")
    ctx.run("verify", merged, rc=0)
    check(shard_files(merged) == shard_files(one), "the merged shard files are not the one run's")
    m, o = load_json(os.path.join(merged, "manifest.json")), load_json(os.path.join(one, "manifest.json"))
    check(sorted(m["subsets"]) == sorted(o["subsets"]), f"subsets {sorted(m['subsets'])}")
    for subset in o["subsets"]:
        for section in ("normalization", "filter_report"):
            got, want = m["subsets"][subset]["sections"].get(section), o["subsets"][subset]["sections"].get(section)
            check(got == want, f"{subset}: the merged {section} differs from the one run's:\n{got}\n{want}")
    check(read_output(merged).keys() == read_output(one).keys(), "the decoder finds other episodes")
    compare_subset(read_output(merged), "franka_pose", where["franka_pose"])
    report = load_json(os.path.join(merged, "report.json"))
    check(report["merged_from"] == [parts["a"], parts["b"]], f"merged_from {report['merged_from']}")

    # Refusals: nothing is written, and each exits with its code.
    bad = os.path.join(ctx.work, "bad")
    p = ctx.run("merge", parts["a"], "-o", bad, rc=1)  # one input: a usage error
    p = ctx.run("merge", parts["a"], os.path.join(ctx.work, "nowhere"), "-o", bad, rc=3)
    check("nowhere/manifest.json" in p.stderr and "no manifest.json" in p.stderr, p.stderr)
    d64 = os.path.join(ctx.work, "in_a")
    ctx.ingest(d64, os.path.join(ctx.work, "a64"), "--image-size", "64", rc=0)
    p = ctx.run("merge", parts["a"], os.path.join(ctx.work, "a64"), "-o", bad, rc=2)
    check(f"ingested with other settings in {parts['a']} and {os.path.join(ctx.work, 'a64')} (image_size 224 vs 64)"
          in p.stderr, p.stderr)
    check(not os.path.exists(bad), "a refused merge left its output")
    before = snapshot(merged)
    p = ctx.run("merge", parts["a"], parts["b"], "-o", merged, rc=3)
    check("the output exists" in p.stderr, p.stderr)
    check(snapshot(merged) == before, "a refused merge changed the existing output")


def lock_holder(out):
    """The pid the lock file <out>/.rold.lock names, None while there is none."""
    try:
        with open(os.path.join(out, ".rold.lock")) as f:
            return json.load(f)["pid"]
    except (OSError, ValueError, KeyError):
        return None


@case
def second_ingest_on_a_running_output_is_refused(ctx):
    """Issue: a second `rold ingest` on an output while the first runs is refused at start
    with the holder's pid, leaves every file of the first as it was, and the first ends with
    the shard set of an undisturbed run."""
    inp, _ = ctx.sources()
    ref = os.path.join(ctx.work, "ref")
    ctx.ingest(inp, ref, rc=0)
    check(not os.path.exists(os.path.join(ref, ".rold.lock")), "a finished ingest leaves its lock file")
    args = ["ingest", "--registry", ctx.registry, "--input", inp, "--workers", "2", "--quiet"]
    # The ingest is short: caught holding its lock within a few tries, then held still, so
    # that the files compared below can change only through the second writer.
    for attempt in range(10):
        out = os.path.join(ctx.work, f"out-{attempt}")
        p = subprocess.Popen([ctx.rold, *args, "--output", out], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        end = time.time() + 60
        while p.poll() is None and lock_holder(out) != p.pid and time.time() < end:
            time.sleep(0.0005)
        if p.poll() is None and lock_holder(out) == p.pid:
            os.kill(p.pid, signal.SIGSTOP)
            break
        p.communicate(timeout=60)
    else:
        raise Failure("the first ingest was never caught running (10 tries)")
    try:
        before = snapshot(out)
        t0 = time.time()
        second = ctx.run(*args, "--output", out)
        took = time.time() - t0
        after = snapshot(out)
        os.kill(p.pid, signal.SIGCONT)
        check(second.returncode == 3, f"the second ingest exited {second.returncode}, expected 3: {second.stderr!r}")
        check(took < 20, f"the refusal took {took:.1f} s")
        check(f"{out} is in use: another rold ingest (pid {p.pid}, started " in second.stderr and
              f"kill {p.pid}" in second.stderr, f"the refusal does not name the holder: {second.stderr!r}")
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        check(changed == [], f"the refused ingest changed {changed} of the first one's files")
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
            p.wait()
    check(p.returncode == 0, f"the first ingest exited {p.returncode}: {err[-1500:]}")
    check(shard_files(out) == shard_files(ref), "the first ingest's shards differ from an undisturbed run's")
    check(load_json(os.path.join(out, "manifest.json"))["subsets"] == load_json(os.path.join(ref, "manifest.json"))["subsets"],
          "the first ingest's manifest differs from an undisturbed run's")
    check(not os.path.exists(os.path.join(out, ".rold.lock")), "the first ingest left its lock file")
    ctx.run("verify", out, rc=0)
    print(f"caught the first ingest at try {attempt + 1}; refused in {took:.2f} s: {second.stderr.strip()}")


@case
def finished_output_refuses_same_size_damage(ctx):
    """docs/ingest.md: 'A different registry, options or input is refused'. A bit flip keeps
    every file's size; the output must stay byte-identical and the re-run must be refused."""
    inp, where, out, first = ctx.finished_output()
    (k, off), = [r for r in records_of(where["franka_pose"], FLAT_TRAIN0) if r[0] == 2]
    flip_bit(os.path.join(inp, FLAT_TRAIN0), off + 12 + 33, 1)
    p = ctx.ingest(inp, out)
    ctx.run("verify", out, rc=0)
    check(p.returncode != 0 and "choose a new --output" in p.stderr,
          f"a re-run over a damaged input (same size, one bit flipped in {FLAT_TRAIN0} at {off + 45}) exited "
          f"{p.returncode}, expected a refusal (docs/ingest.md: 'A different registry, options or input is "
          f"refused'); stderr: {p.stderr.strip()[-500:]!r}")
    check(snapshot(out) == first, "a damaged input changed the finished output")

# ---- the simulated corpus, read by an independent RLDS reader (issue 4) -------------------------


def tfds_leaves(node, path="", per_step=False, out=None):
    """{flattened key: (kind, dtype, shape, per_step, encoding)} of a TFDS features.json node,
    read as TFDS writes it (formats.md 3): FeaturesDict, the `steps` Dataset (a sequence),
    and the Tensor / Scalar / Image / Text / ClassLabel leaves."""
    out = {} if out is None else out
    if "featuresDict" in node:
        for k, v in node["featuresDict"]["features"].items():
            tfds_leaves(v, f"{path}/{k}" if path else k, per_step, out)
    elif "sequence" in node:
        tfds_leaves(node["sequence"]["feature"], path, True, out)
    else:
        kind = next(k for k in ("tensor", "image", "text", "classLabel") if k in node)
        spec = node[kind] if isinstance(node[kind], dict) else {}
        shape = [int(d) for d in spec.get("shape", {}).get("dimensions", [])]
        dtype = spec.get("dtype", {"text": "string", "classLabel": "int64"}.get(kind, "uint8"))
        out[path] = (kind, dtype, shape, per_step, spec.get("encoding", "none"))
    return out


def read_tfds_dir(d):
    """Every episode of a TFDS directory, checked against its own features.json and
    dataset_info.json: shard names and counts, one list per declared key of the kind its
    dtype implies, one step count for all per-step keys, image bytes that are JPEG or PNG,
    is_first / is_last where declared. Returns (episodes, steps)."""
    leaves = tfds_leaves(load_json(os.path.join(d, "features.json")))
    info = load_json(os.path.join(d, "dataset_info.json"))
    episodes = steps = 0
    for split in info["splits"]:
        lengths = [int(x) for x in split["shardLengths"]]
        for i, want in enumerate(lengths):
            name = f"{info['name']}-{split['name']}.tfrecord-{i:05d}-of-{len(lengths):05d}"
            with open(os.path.join(d, name), "rb") as f:
                data = f.read()
            records = list(td.split_records(data, name))
            check(len(records) == want, f"{d}/{name}: {len(records)} records, dataset_info.json says {want}")
            for off, payload, _ in records:
                ex = td.parse_example(payload)
                check(set(ex) == set(leaves), f"{name} @{off}: keys {sorted(set(ex) ^ set(leaves))} differ "
                                              f"from features.json")
                T = None
                for key, (kind, dtype, shape, per_step, enc) in leaves.items():
                    lk, vals = ex[key]
                    as_bytes = kind in ("image", "text") or dtype == "string" or enc != "none"
                    want_kind = "bytes_list" if as_bytes else ("float_list" if dtype.startswith("float")
                                                               else "int64_list")
                    check(lk == want_kind or not vals, f"{name} @{off}: {key} is a {lk}, its dtype needs {want_kind}")
                    per = 1 if as_bytes else math.prod(shape)
                    check(len(vals) % per == 0, f"{name} @{off}: {key}: {len(vals)} values, {per} per step")
                    n = len(vals) // per
                    if not per_step:
                        check(n == 1, f"{name} @{off}: episode-level {key} has {n} entries")
                        continue
                    T = n if T is None else T
                    check(n == T, f"{name} @{off}: {key} has {n} steps, others {T}")
                    if kind == "image":
                        check(all(v[:3] == b"\xff\xd8\xff" or v[:8] == b"\x89PNG\r\n\x1a\n" for v in vals),
                              f"{name} @{off}: {key} holds bytes that are neither JPEG nor PNG")
                for flag, at in (("steps/is_first", 0), ("steps/is_last", -1)):
                    if flag in ex and T:
                        check(ex[flag][1][at] == 1 and sum(ex[flag][1]) == 1, f"{name} @{off}: {flag} {ex[flag][1]}")
                episodes += 1
                steps += T or 0
    return episodes, steps


@case
def sim_corpus_is_read_by_an_independent_rlds_reader(ctx):
    """The OXE-like corpus of `rold sim generate --preset tiny` (27 TFDS directories), parsed
    record by record with the script's own reading of the TFDS layout; counts against the
    generator's sim_corpus.json."""
    sim = os.path.join(ctx.work, "sim")
    ctx.run("sim", "generate", "--preset", "tiny", "--output", sim, "--workers", "2", rc=0)
    summary = load_json(os.path.join(sim, "sim_corpus.json"))
    dirs = sorted(os.path.join(sim, n, v) for n in os.listdir(sim) if os.path.isdir(os.path.join(sim, n))
                  for v in os.listdir(os.path.join(sim, n)))
    check(len(dirs) == len(summary["subsets"]) == 27, f"{len(dirs)} TFDS directories, "
                                                      f"{len(summary['subsets'])} subsets in sim_corpus.json")
    by_name = {s["name"]: s for s in summary["subsets"]}
    for d in dirs:
        name = os.path.basename(os.path.dirname(d))
        episodes, steps = read_tfds_dir(d)
        check(episodes == by_name[name]["episodes"] and steps == by_name[name]["steps"],
              f"{name}: read {episodes} episodes / {steps} steps, sim_corpus.json says "
              f"{by_name[name]['episodes']} / {by_name[name]['steps']}")
    print(f"{len(dirs)} TFDS directories, {sum(s['episodes'] for s in summary['subsets'])} episodes read")


if __name__ == "__main__":
    sys.exit(harness.main("ingest_test", lambda a: make_fixture(a.rold, os.path.join(a.work, "fixture")),
                          lambda a: Ctx(a.rold, a.work, a.case)))
