#!/usr/bin/env python3
"""Independent decoder of a rold shard set: TFRecord framing + tf.train.Example.

Standard library only and no code shared with rold: its own CRC-32C (table built here from
the polynomial), its own protobuf wire parser, its own reading of FORMAT.md (manifest seal,
sidecar index). Reads every record of every shard named in ROOT/manifest.json and checks
framing, whole-file checksums, counts, the index, and the keys of each episode.

  tfrecord_decode.py ROOT                  one line per record, exit 1 on any problem
  tfrecord_decode.py ROOT --synthetic      also check values against the synthetic formulas
  tfrecord_decode.py ROOT --json           a JSON summary
  tfrecord_decode.py ROOT --episode K [--subset S]   episode K as JSON, every value

Problems are printed as "tfrecord_decode: <file>: offset <o>: <what>" on stderr.
"""
import argparse
import json
import os
import struct
import sys

# ---- CRC-32C (Castagnoli, reflected 0x82F63B78) and TFRecord masking ------------------

def _make_table():
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _make_table()


def crc32c(data, crc=0):
    c = crc ^ 0xFFFFFFFF
    t = _TABLE
    for b in data:
        c = t[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def mask(crc):
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF


assert crc32c(b"123456789") == 0xE3069283
assert crc32c(bytes(32)) == 0x8A9136AA
assert crc32c(bytes(range(32))) == 0x46DD794E


class Problem(Exception):
    def __init__(self, file, offset, what):
        super().__init__(f"{file}: offset {offset}: {what}" if offset is not None else f"{file}: {what}")
        self.file, self.offset, self.what = file, offset, what


def split_records(data, name):
    """Yields (offset, payload, stored footer) of each record; raises Problem on damage."""
    o = 0
    while o < len(data):
        if len(data) - o < 12:
            raise Problem(name, o, f"truncated record header ({len(data) - o} bytes)")
        (n,) = struct.unpack_from("<Q", data, o)
        (hcrc,) = struct.unpack_from("<I", data, o + 8)
        if hcrc != mask(crc32c(data[o:o + 8])):
            raise Problem(name, o, "corrupted record length (header checksum)")
        if n + 4 > len(data) - o - 12:
            raise Problem(name, o + 12, f"truncated record payload (length {n})")
        payload = data[o + 12:o + 12 + n]
        (fcrc,) = struct.unpack_from("<I", data, o + 12 + n)
        if fcrc != mask(crc32c(payload)):
            raise Problem(name, o + 12, "corrupted record payload (payload checksum)")
        yield o, payload, fcrc
        o += 16 + n


# ---- protobuf wire format and tf.train.Example ------------------------------------------

class WireError(Exception):
    pass


def read_varint(buf, i):
    result, shift = 0, 0
    while True:
        if i >= len(buf):
            raise WireError("truncated varint")
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result & 0xFFFFFFFFFFFFFFFF, i
        shift += 7
        if shift >= 70:
            raise WireError("varint too long")


def fields(buf):
    """Yields (field number, wire type, value) of a message; groups are skipped."""
    i = 0
    depth = []
    while i < len(buf):
        tag, i = read_varint(buf, i)
        field, wire = tag >> 3, tag & 7
        if field == 0:
            raise WireError("field number 0")
        if wire == 0:
            v, i = read_varint(buf, i)
        elif wire in (1, 5):  # fixed64, fixed32
            n = 8 if wire == 1 else 4
            if i + n > len(buf):
                raise WireError(f"truncated fixed{8 * n}")
            v = buf[i:i + n]
            i += n
        elif wire == 2:
            n, i = read_varint(buf, i)
            if n > len(buf) - i:
                raise WireError("length runs past the message")
            v = buf[i:i + n]
            i += n
        elif wire == 3:
            depth.append(field)
            continue
        elif wire == 4:
            if not depth or depth.pop() != field:
                raise WireError("unmatched end group")
            continue
        else:
            raise WireError(f"wire type {wire}")
        if not depth:
            yield field, wire, v
    if depth:
        raise WireError("unterminated group")


def to_int64(u):
    return u - (1 << 64) if u >= 1 << 63 else u


def parse_feature(buf, into):
    """Merges a Feature message into `into` = [kind, values] (protobuf merge semantics)."""
    for field, wire, v in fields(buf):
        if field not in (1, 2, 3):
            continue
        if wire != 2:
            raise WireError(f"Feature field {field} with wire type {wire}")
        kind = {1: "bytes_list", 2: "float_list", 3: "int64_list"}[field]
        if into[0] != kind:  # oneof: another kind replaces
            into[0], into[1] = kind, []
        for f, w, x in fields(v):
            if f != 1:
                continue
            if kind == "bytes_list":
                if w != 2:
                    raise WireError("BytesList.value wire type")
                into[1].append(bytes(x))
            elif kind == "float_list":
                if w == 5:
                    into[1].append(struct.unpack("<f", x)[0])
                elif w == 2:
                    if len(x) % 4:
                        raise WireError("packed floats not a multiple of 4 bytes")
                    into[1].extend(struct.unpack(f"<{len(x) // 4}f", x))
                else:
                    raise WireError("FloatList.value wire type")
            else:
                if w == 0:
                    into[1].append(to_int64(x))
                elif w == 2:
                    j = 0
                    while j < len(x):
                        u, j = read_varint(x, j)
                        into[1].append(to_int64(u))
                else:
                    raise WireError("Int64List.value wire type")


def parse_example(buf):
    """{key: (kind, [values])}; a repeated key: the last entry wins."""
    out = {}
    for field, wire, features in fields(buf):
        if field != 1:
            continue
        if wire != 2:
            raise WireError("Example.features wire type")
        for f, w, entry in fields(features):
            if f != 1:
                continue
            if w != 2:
                raise WireError("Features.feature wire type")
            key, value = b"", [None, []]
            for ef, ew, ev in fields(entry):
                if ef == 1 and ew == 2:
                    key = bytes(ev)
                elif ef == 2 and ew == 2:
                    parse_feature(ev, value)
            out[key.decode("utf-8")] = (value[0], value[1])
    return out


# ---- rold's episode keys (FORMAT.md 3) -------------------------------------------------

REQUIRED = {
    "episode_metadata/subset": "bytes_list", "episode_metadata/source_file": "bytes_list",
    "episode_metadata/source_episode_index": "int64_list", "episode_metadata/embodiment": "bytes_list",
    "episode_metadata/num_steps": "int64_list", "steps/is_first": "int64_list",
    "steps/is_last": "int64_list", "steps/is_terminal": "int64_list",
    "steps/action": "float_list", "steps/action_mask": "int64_list",
}


def check_episode(ex):
    """Raises WireError when the Example is not a well-formed rold episode; returns T."""
    for k, kind in REQUIRED.items():
        if k not in ex:
            raise WireError(f"key '{k}' is missing")
        if ex[k][0] != kind:
            raise WireError(f"key '{k}' is {ex[k][0]}, expected {kind}")
    for k in ("episode_metadata/subset", "episode_metadata/source_file", "episode_metadata/embodiment",
              "episode_metadata/source_episode_index", "episode_metadata/num_steps"):
        if len(ex[k][1]) != 1:
            raise WireError(f"key '{k}' holds {len(ex[k][1])} values, expected 1")
    T = ex["episode_metadata/num_steps"][1][0]
    if T < 1:
        raise WireError(f"num_steps {T}")
    first = [1] + [0] * (T - 1)
    last = [0] * (T - 1) + [1]
    if ex["steps/is_first"][1] != first:
        raise WireError("steps/is_first is not 1 at step 0 only")
    if ex["steps/is_last"][1] != last or ex["steps/is_terminal"][1] != last:
        raise WireError("steps/is_last or is_terminal is not 1 at the last step only")
    n = len(ex["steps/action"][1])
    if n == 0 or n % T:
        raise WireError(f"steps/action holds {n} values for {T} steps")
    if len(ex["steps/action_mask"][1]) != n or any(m not in (0, 1) for m in ex["steps/action_mask"][1]):
        raise WireError("steps/action_mask is not 0/1 of the action's shape")
    for key, (kind, values) in ex.items():
        if key in ("steps/observation/state", "steps/reward", "steps/language_embedding"):
            if kind != "float_list" or len(values) % T or (key == "steps/reward" and len(values) != T):
                raise WireError(f"key '{key}' has {len(values)} {kind} values for {T} steps")
        elif key == "steps/language_instruction" or key.endswith("/jpeg") or key.endswith("/feature"):
            if kind != "bytes_list" or len(values) != T:
                raise WireError(f"key '{key}' has {len(values)} {kind} values for {T} steps")
            if key.endswith("/feature") and (len(values[0]) % 2 or any(len(v) != len(values[0]) for v in values)):
                raise WireError(f"key '{key}' blobs are not equal-size float16 arrays")
    return T


def check_synthetic(ex):
    """The values of rold's synthetic episodes (shards/src/synthetic.cc), recomputed here."""
    i = ex["episode_metadata/source_episode_index"][1][0]
    T = ex["episode_metadata/num_steps"][1][0]
    if T != 4 + (i * 7919) % 37:
        raise WireError(f"episode {i}: {T} steps, the generator makes {4 + (i * 7919) % 37}")
    real = 1 + i % 7
    want = []
    for t in range(T):
        for d in range(7):
            want.append(float((i % 1000) * 1000 + t % 1000) + 0.125 * d if d < real else 0.0)
    if ex["steps/action"][1] != want:
        raise WireError(f"episode {i}: steps/action differs from the generator's")
    if ex["steps/action_mask"][1] != [1 if d < real else 0 for _ in range(T) for d in range(7)]:
        raise WireError(f"episode {i}: steps/action_mask differs from the generator's")
    if "steps/observation/state" in ex:
        s = ex["steps/observation/state"][1]
        S = len(s) // T
        if s != [-(float((i % 1000) * 1000 + t % 1000) + 0.125 * d) for t in range(T) for d in range(S)]:
            raise WireError(f"episode {i}: steps/observation/state differs from the generator's")
    if "steps/reward" in ex and ex["steps/reward"][1] != [0.0] * (T - 1) + [1.0]:
        raise WireError(f"episode {i}: steps/reward differs from the generator's")
    if ex["episode_metadata/embodiment"][1][0] != f"synthetic_arm_{i % 3}".encode():
        raise WireError(f"episode {i}: embodiment differs from the generator's")


# ---- the shard set -------------------------------------------------------------------------

def manifest_seal(manifest):
    rest = {k: v for k, v in manifest.items() if k != "manifest_crc32c"}
    text = json.dumps(rest, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return f"{crc32c(text.encode('utf-8')):08x}"


def read_index(data, name):
    if len(data) < 40 or data[:8] != b"ROLDIDX\0" or data[-4:] != b"IDX1":
        raise Problem(name, 0, "not a rold index (size or magic)")
    version, entry_size, count, shard_bytes = struct.unpack_from("<IIQQ", data, 8)
    if version != 1 or entry_size != 24 or len(data) != 32 + 24 * count + 8:
        raise Problem(name, 8, "index version, entry size or length wrong")
    (seal,) = struct.unpack_from("<I", data, len(data) - 8)
    if seal != mask(crc32c(data[:-8])):
        raise Problem(name, len(data) - 8, "index checksum mismatch")
    entries = [struct.unpack_from("<QQII", data, 32 + 24 * k) for k in range(count)]
    return shard_bytes, entries


def decode_set(root, synthetic=False, on_record=None):
    """Reads everything; returns (summary, problems). on_record(subset, k, file, offset, ex)."""
    problems = []
    mpath = os.path.join(root, "manifest.json")
    with open(mpath, "rb") as f:
        manifest = json.loads(f.read().decode("utf-8"))
    if manifest.get("manifest_crc32c") != manifest_seal(manifest):
        problems.append(Problem(mpath, None, "manifest_crc32c does not match its content"))
    summary = {"subsets": {}}
    for subset in sorted(manifest["subsets"]):
        info = manifest["subsets"][subset]
        episodes = steps = nbytes = 0
        for sh in info["shards"]:
            name = os.path.join(root, sh["file"])
            try:
                with open(name, "rb") as f:
                    data = f.read()
            except OSError as e:
                problems.append(Problem(name, None, f"cannot read: {e.strerror}"))
                continue
            if len(data) != sh["bytes"]:
                problems.append(Problem(name, None, f"{len(data)} bytes, the manifest lists {sh['bytes']}"))
            if f"{crc32c(data):08x}" != sh["crc32c"]:
                problems.append(Problem(name, None, "whole-file crc32c differs from the manifest's"))
            seen = []
            try:
                for offset, payload, footer in split_records(data, name):
                    try:
                        ex = parse_example(payload)
                        T = check_episode(ex)
                        if synthetic:
                            check_synthetic(ex)
                    except (WireError, UnicodeDecodeError) as e:
                        problems.append(Problem(name, offset, f"bad example: {e}"))
                        T, ex = 0, None
                    seen.append((offset, len(payload), T, footer))
                    if ex is not None and on_record:
                        on_record(subset, episodes + len(seen) - 1, name, offset, ex)
                    steps += T
            except Problem as p:
                problems.append(p)
            episodes += len(seen)
            nbytes += len(data)
            if len(seen) != sh["episodes"] or sum(s[2] for s in seen) != sh["steps"]:
                problems.append(Problem(name, None, f"{len(seen)} episodes, the manifest lists {sh['episodes']}"))
            iname = os.path.join(root, sh["index"])
            try:
                with open(iname, "rb") as f:
                    idata = f.read()
                shard_bytes, entries = read_index(idata, iname)
                if shard_bytes != len(data) or [tuple(e) for e in entries] != [tuple(s) for s in seen]:
                    problems.append(Problem(iname, None, "index entries disagree with the records"))
            except OSError as e:
                problems.append(Problem(iname, None, f"cannot read: {e.strerror}"))
            except Problem as p:
                problems.append(p)
        if (episodes, steps, nbytes) != (info["episodes"], info["steps"], info["bytes"]):
            problems.append(Problem(mpath, None, f"subset {subset}: counts differ from its shards"))
        summary["subsets"][subset] = {"episodes": episodes, "steps": steps, "bytes": nbytes,
                                      "shards": len(info["shards"])}
    return summary, problems


def episode_json(ex):
    out = {}
    for key in sorted(ex):
        kind, values = ex[key]
        if kind == "bytes_list":
            if key.endswith("/feature"):
                values = [list(struct.unpack(f"<{len(v) // 2}e", v)) for v in values]
            elif key.endswith("/jpeg"):
                values = [len(v) for v in values]  # sizes; the images themselves are binary
            else:
                values = [v.decode("utf-8", "replace") for v in values]
        out[key] = {"kind": kind, "values": values}
    return out


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    ap.add_argument("--synthetic", action="store_true", help="check values against the synthetic generator")
    ap.add_argument("--json", action="store_true", help="print a JSON summary")
    ap.add_argument("--episode", type=int, help="print episode K (subset-name order, or of --subset) as JSON")
    ap.add_argument("--subset")
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)

    found = {}
    lines = []

    def on_record(subset, k, file, offset, ex):
        found[(subset, k)] = ex
        lines.append(f"{file} offset {offset} episode {ex['episode_metadata/source_episode_index'][1][0]} "
                     f"steps {ex['episode_metadata/num_steps'][1][0]} keys {len(ex)}")

    try:
        summary, problems = decode_set(args.root, args.synthetic, on_record)
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"tfrecord_decode: {args.root}: cannot read the manifest: {e}", file=sys.stderr)
        return 1
    for p in problems:
        print(f"tfrecord_decode: {p}", file=sys.stderr)
    if args.episode is not None:
        k, subset = args.episode, args.subset
        if subset is None:
            for name in sorted(summary["subsets"]):
                if k < summary["subsets"][name]["episodes"]:
                    subset = name
                    break
                k -= summary["subsets"][name]["episodes"]
        if (subset, k) not in found:
            print(f"tfrecord_decode: no episode {args.episode}", file=sys.stderr)
            return 1
        print(json.dumps({"subset": subset, "episode_in_subset": k, "features": episode_json(found[(subset, k)])}))
    elif args.json:
        summary["records"] = len(found)
        summary["problems"] = [str(p) for p in problems]
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print("\n".join(lines))
        print(f"{len(found)} records decoded, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
