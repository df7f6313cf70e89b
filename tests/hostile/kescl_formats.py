"""Generators for the formats the reliability work owns: model JSON, capture files, capture
journals, sample and direction CSVs, and plan files.

Valid documents are built from formats/model.md and formats/capture.md (the
parameter tables, the header-key table, the journal's line layout and CRC),
not from kescl's code, so a reader that drifts from its spec shows up here.
"""

from __future__ import annotations

import hashlib
import json
import re
import struct
from pathlib import Path

from hostile import Case, generator

SPECS = Path(__file__).resolve().parents[2] / "formats"
HUGE = 1 << 40                       # a sparse file of 1 TiB: takes no disk, bounds every reader
DEEP = "[" * 100_000


# --- shared mutations of text files ---------------------------------------------------------

def encoding_variants(name: str, text: str) -> dict[str, bytes]:
    """The same content in encodings and shapes a reader must refuse (or read) cleanly."""
    return {
        "empty file": b"",
        "only whitespace": b"  \n\n\t\n",
        "UTF-16": text.encode("utf-16"),
        "latin-1 byte": text.replace("0", "\xe9", 1).encode("latin-1"),
        "NUL bytes": text.encode()[: len(text) // 2] + b"\0" * 64,
        "truncated in half": text.encode()[: len(text) // 2],
        "random bytes": bytes(range(256)) * 8,
    }


def file_shapes(fmt: str, name: str, commands, **extra) -> list[Case]:
    """The input as a folder, a link to a device that never ends, and a huge sparse file."""
    return [
        Case(fmt, "a folder", commands, folders=[name], subject=name, **extra),
        Case(fmt, "link to /dev/zero", commands, links={name: "/dev/zero"}, subject=name, **extra),
        Case(fmt, "1 TiB sparse file", commands, sparse={name: HUGE}, subject=name, **extra),
    ]


# --- model files (formats/model.md) ---------------------------------------------------------

def model_tables() -> dict[str, list[dict]]:
    """{model: [{name, kind, lo, hi, default}]} from the spec's parameter tables."""
    text = (SPECS / "model.md").read_text()
    models, current = {}, None
    for line in text.splitlines():
        m = re.match(r"### `([\w-]+)`", line)
        if m:
            current = models.setdefault(m.group(1), [])
            continue
        m = re.match(r"\| `(\w+)` \| ([^|]+) \| \[([^,]+), ([^\]]+)\] \| ([^|]+) \|", line)
        if m and current is not None:
            default = m.group(5).strip()
            current.append({"name": m.group(1), "kind": m.group(2).strip(), "lo": float(m.group(3)),
                            "hi": float(m.group(4)),
                            "default": None if default == "—" else json.loads(default)})
            continue
        m = re.match(r"\| `(\w+)` \| one of ([^|]+) \| — \| ([^|]+) \|", line)  # a choice parameter
        if m and current is not None:
            current.append({"name": m.group(1), "kind": "choice",
                            "choices": re.findall(r'`"([^"]+)"`', m.group(2)),
                            "default": json.loads(m.group(3).strip())})
    return models


def valid_value(p: dict):
    if p["kind"].startswith("list"):
        lo, hi = p["lo"], p["hi"]
        return [min(max(v, lo), hi) for v in (1.0, 0.8, 0.5, 0.2)]
    return p["default"]


def valid_model(name: str, params: list[dict]) -> dict:
    return {"format": "kescl-model", "version": 1, "model": name,
            "params": {p["name"]: valid_value(p) for p in params}, "provenance": {"note": "corpus"}}


DIRECTIONS = b"theta_i,phi_i,theta_o,phi_o\n45,0,45,180\n30,90,60,270\n"
MODEL_COMMANDS = [["info", "{m.json}"], ["eval", "{m.json}", "--csv", "{d.csv}", "-o", "{out.csv}"],
                  ["export-usd", "{m.json}", "-o", "{out.usda}", "--tables", "none"],
                  ["tabulate", "{m.json}", "-o", "{t.binary}"],
                  ["render", "{m.json}", "-o", "{r.png}", "--width", "8"]]


@generator("model JSON")
def model_cases() -> list[Case]:
    tables = model_tables()
    cases = []

    def case(name, data, valid=False, commands=None, slow=False):
        if not isinstance(data, (str, bytes)):
            data = json.dumps(data)
        if isinstance(data, str):
            data = data.encode()
        cases.append(Case("model JSON", name, commands or MODEL_COMMANDS,
                          files={"m.json": data, "d.csv": DIRECTIONS}, subject="m.json", valid=valid,
                          slow=slow))

    for name, params in tables.items():
        # controls: every model (full-size tabulate and render take minutes; export-usd seconds)
        case(f"valid {name}", valid_model(name, params), valid=True, commands=MODEL_COMMANDS[:2])
        case(f"valid {name} (USD)", valid_model(name, params), valid=True, commands=[MODEL_COMMANDS[2]],
             slow=True)
    for name in ("ggx-aniso", "kes"):
        params = tables[name]
        base = valid_model(name, params)
        for p in params:
            v = valid_value(p)
            span = p["hi"] - p["lo"]
            bad = {"as string": json.dumps(v) if not isinstance(v, list) else "1,2",
                   "as true": True, "as null": None, "as object": {"value": v},
                   "below bounds": p["lo"] - max(span, 1.0), "above bounds": p["hi"] + max(span, 1.0),
                   "nested list": [[v]], "empty list": []}
            if p["kind"].startswith("number or"):
                bad["two channels"] = [p["lo"], p["lo"]]
            for what, value in bad.items():
                doc = json.loads(json.dumps(base))
                doc["params"][p["name"]] = value
                case(f"{name} {p['name']} {what}", doc)
            for literal in ("NaN", "Infinity", "1e999"):
                text = json.dumps(base).replace(json.dumps(p["name"]) + ": " + json.dumps(v),
                                                json.dumps(p["name"]) + ": " + literal, 1)
                case(f"{name} {p['name']} {literal}", text)
    for p in tables["kes-microfacet"]:
        if p["kind"] == "choice":  # every choice is valid; anything else is refused
            base = valid_model("kes-microfacet", tables["kes-microfacet"])
            for choice in p["choices"]:
                case(f"kes-microfacet {p['name']} {choice}",
                     {**base, "params": {**base["params"], p["name"]: choice}}, valid=True,
                     commands=MODEL_COMMANDS[:2])
            for what, value in {"unknown": "other", "as number": 1, "as list": p["choices"],
                                "as null": None, "in capitals": p["choices"][0].upper()}.items():
                case(f"kes-microfacet {p['name']} {what}",
                     {**base, "params": {**base["params"], p["name"]: value}})
    base = valid_model("ggx-aniso", tables["ggx-aniso"])
    for what, change in {
        "model as list": {"model": ["ggx-aniso"]}, "model as number": {"model": 5},
        "model unknown": {"model": "velvet"}, "format wrong": {"format": "kescl-table"},
        "format as number": {"format": 1}, "version 3": {"version": 3}, "version 0": {"version": 0},
        "version true": {"version": True},
        "version as string": {"version": "1"}, "params as list": {"params": [0.2]},
        "params as string": {"params": "alpha_x=0.2"}, "provenance as string": {"provenance": "fit"},
        "unknown parameter": {"params": {**base["params"], "roughness": 0.2}},
    }.items():
        case(what, {**base, **change})
    missing = dict(base)
    del missing["model"]
    case("model missing", missing)
    case("document is a list", [base])
    case("document is a number", 3)
    case("100,000 nested lists", DEEP)
    case("100,000 nested lists in provenance", json.dumps(base)[:-1] + ', "x": ' + DEEP)
    case("two documents", json.dumps(base) * 2)
    for what, data in encoding_variants("m.json", json.dumps(base)).items():
        case(what, data)
    cases += file_shapes("model JSON", "m.json", MODEL_COMMANDS, files={"d.csv": DIRECTIONS})
    return cases


# --- capture files (formats/capture.md) -----------------------------------------------------

CALIBRATED = ["theta_i", "phi_i", "theta_o", "phi_o", "f_r", "f_g", "f_b"]
MEASURED = CALIBRATED + ["raw_r", "raw_g", "raw_b", "spread_r", "spread_g", "spread_b", "exposure_ms",
                         "white_r", "white_g", "white_b"]


def capture_rows(n: int = 12, measured: bool = False) -> list[list[float]]:
    rows = []
    for k in range(n):
        ti = 10.0 + 6.0 * k
        f = [0.5 / (1 + k), 0.4 / (1 + k), 0.3 / (1 + k)]
        row = [ti, float(45 * (k % 4)), 90.0 - ti, float(45 * (k % 4) + 180), *f]
        if measured:
            row += [1000.0 + k, 900.0 + k, 800.0 + k, 10.0, 9.0, 8.0, 5.0 + k, 3.0, 2.8, 2.4]
        rows.append(row)
    return rows


def samples_sha256(rows) -> str:
    """The spec's hash: float64 little-endian N x 7 (geometry and f) in row order."""
    return hashlib.sha256(b"".join(struct.pack("<7d", *r[:7]) for r in rows)).hexdigest()


def capture_text(header: dict, columns, rows, row_text=None) -> str:
    items = [f"#  {json.dumps(k)}: {json.dumps(v)}" for k, v in header.items()]
    lines = ["# kescl-capture 1", "# {", ",\n".join(items), "# }", " ".join(columns)]
    body = row_text if row_text is not None else [" ".join(map(repr, r)) for r in rows]
    return "\n".join(lines + body) + "\n"


def capture_header(rows, measured: bool) -> dict:
    h = {"format": "kescl-capture", "version": 1}
    if measured:
        h.update({"device": {"maker": "KESCL", "model": "VOGM-4", "serial": "SIM0001", "firmware": "1.0",
                             "protocol": 1},
                  "port": "sim", "sim": {"fabric": "satin", "seed": 1, "noise": 1.0, "fault_rate": 0.0,
                                         "speedup": 10000.0},
                  "plan": {"name": "corpus.plan", "sha256": "0" * 64, "n_poses": len(rows)},
                  "white_reference": {"plate": "VWR-99-001", "reflectance": 0.99, "readings": []},
                  "roi_pixels": 400, "started": "2026-01-01T00:00:00+00:00",
                  "finished": "2026-01-01T00:01:00+00:00", "duration_s": 60.0, "sessions": 1,
                  "channels": 3, "driver": {"kescl": "0.1.0", "timeout_s": 1.0, "retries": 5},
                  "link": {"exchanges": 10, "retries": 0, "timeouts": 0, "garbled": 0}})
    else:
        h.update({"source": {"kind": "csv", "file": "in.csv", "sha256": "0" * 64}, "channels": 3,
                  "created": "2026-01-01T00:00:00+00:00", "ignored_columns": []})
    h.update({"n_samples": len(rows), "columns": MEASURED if measured else CALIBRATED,
              "units": {"theta_i, phi_i, theta_o, phi_o": "degrees"}, "samples_sha256": samples_sha256(rows)})
    return h


def header_keys() -> list[str]:
    """The keys of the spec's header table (`a`, `b` rows give both)."""
    text = (SPECS / "capture.md").read_text()
    section = text.split("## Header keys", 1)[1].split("\n## ", 1)[0]
    keys = []
    for line in section.splitlines():
        m = re.match(r"\| ((?:`\w+`(?:, )?)+) \|", line)
        if m:
            keys += re.findall(r"`(\w+)`", m.group(1))
    return keys


GGX = json.dumps({"format": "kescl-model", "version": 1, "model": "ggx-aniso", "params": {}}).encode()
CAPTURE_COMMANDS = [["info", "{c.capture}"], ["export-csv", "{c.capture}", "-o", "{out.csv}"],
                    ["score", "{m.json}", "{c.capture}"],
                    ["fit", "{c.capture}", "--model", "ggx-aniso", "-o", "{f.json}", "--max-time", "0.5"]]


@generator("capture files")
def capture_cases() -> list[Case]:
    cases = []

    def case(name, text, valid=False):
        data = text.encode() if isinstance(text, str) else text
        cases.append(Case("capture files", name, CAPTURE_COMMANDS, files={"c.capture": data, "m.json": GGX},
                          subject="c.capture", valid=valid))

    for measured in (False, True):
        rows = capture_rows(measured=measured)
        cols = MEASURED if measured else CALIBRATED
        header = capture_header(rows, measured)
        good = capture_text(header, cols, rows)
        kind = "measured" if measured else "calibrated"
        case(f"valid {kind}", good, valid=True)
        # every header key of the spec, with a value of the wrong type
        for key in header_keys():
            if key == "units" or key not in header:
                continue                    # free-form, or not a key of this layout
            value = header.get(key)
            wrong = ({"as string": "KESCL VOGM-4"} if isinstance(value, (dict, list)) or value is None else
                     {"as string": str(value), "as list": [value]} if not isinstance(value, str) else
                     {"as number": 5, "as object": {"text": value}})
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                wrong["as true"] = True
            for what, v in wrong.items():
                case(f"{kind} header {key} {what}", capture_text({**header, key: v}, cols, rows))
        for what, change in {"n_samples 0": 0, "n_samples -1": -1, "n_samples more": len(rows) + 1,
                             "n_samples fewer": len(rows) - 1, "n_samples 2^64": 2 ** 64}.items():
            case(f"{kind} {what}", capture_text({**header, "n_samples": change}, cols, rows))
        case(f"{kind} columns unknown", capture_text({**header, "columns": cols[:-1]}, cols[:-1],
                                                     [r[:-1] for r in rows]))
        case(f"{kind} column line differs", good.replace(" ".join(cols), " ".join(reversed(cols)), 1))
        body = [" ".join(map(repr, r)) for r in rows]
        for what, cell in {"word": "abc", "NaN": "nan", "inf": "inf", "1e999": "1e999", "digit separator":
                           "1_0", "empty": "", "hex": "0x10", "comma decimal": "0,5"}.items():
            edited = list(body)
            cells = edited[3].split(" ")
            cells[4] = cell
            edited[3] = " ".join(cells)
            case(f"{kind} row cell {what}", capture_text(header, cols, rows, edited))
        for what, (j, v) in {"theta 95": (0, 95.0), "theta -1": (0, -1.0), "phi 400": (1, 400.0),
                             "negative f": (4, -0.1)}.items():
            bad_rows = [list(r) for r in rows]
            bad_rows[2][j] = v
            case(f"{kind} {what}", capture_text({**header, "samples_sha256": samples_sha256(bad_rows)},
                                                cols, bad_rows))
        if measured:
            bad_rows = [list(r) for r in rows]
            bad_rows[2][13] = 0.0
            case("measured exposure 0", capture_text(header, cols, bad_rows))
        edited = list(body)
        edited[5] = edited[5] + " 1.0"
        case(f"{kind} row with an extra number", capture_text(header, cols, rows, edited))
        case(f"{kind} torn last row", good[:-1])
        edited = list(body)
        cells = edited[4].split(" ")
        cells[4] = repr(rows[4][4] * 1.5)
        edited[4] = " ".join(cells)
        case(f"{kind} sha256 mismatch", capture_text(header, cols, rows, edited))
        case(f"{kind} header not JSON", good.replace('"version": 1', '"version" 1', 1))
        case(f"{kind} header is a list", good.replace("# {", "# [", 1).replace("# }", "# ]", 1))
        case(f"{kind} header nests 100,000 deep", good.replace('#  "format"', f'#  "x": {DEEP}\n#  "format"', 1))
        case(f"{kind} magic wrong", good.replace("# kescl-capture 1", "# kescl-table 1", 1))
        case(f"{kind} version 2", good.replace("# kescl-capture 1", "# kescl-capture 2", 1))
        case(f"{kind} no rows", capture_text(header, cols, rows, []))
    rows = capture_rows()
    good = capture_text(capture_header(rows, False), CALIBRATED, rows)
    for what, data in encoding_variants("c.capture", good).items():
        case(what, data)
    cases += file_shapes("capture files", "c.capture", CAPTURE_COMMANDS, files={"m.json": GGX})
    return cases


# --- capture journals (formats/capture.md, "The capture journal") ---------------------------

def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def journal_line(record, body: bytes | None = None) -> bytes:
    body = body if body is not None else json.dumps(record, separators=(",", ":")).encode()
    return body + b"*%04X\n" % crc16_ccitt_false(body)


POSES = [[60.0, 0.0, 30.0, 180.0], [45.0, 90.0, 45.0, 270.0], [30.0, 45.0, 60.0, 225.0]]


def plan_sha256(poses) -> str:
    return hashlib.sha256("".join("%.6f %.6f %.6f %.6f\n" % tuple(p) for p in poses).encode()).hexdigest()


def journal_records() -> list[dict]:
    header = {"journal": 1, "plan": {"name": "corpus.plan", "sha256": plan_sha256(POSES), "poses": POSES},
              "port": "sim", "sim": {"fabric": "satin", "seed": 0, "noise": 1.0, "fault_rate": 0.0,
                                     "speedup": 10000.0},
              "device": {"maker": "KESCL", "model": "VOGM-4", "serial": "SIM0000", "firmware": "1.0",
                         "protocol": 1},
              "started": "2026-01-01T00:00:00+00:00",
              "white_reference": {"plate": "VWR-99-001", "reflectance": 0.99},
              "driver": {"kescl": "0.1.0", "timeout_s": 1.0, "retries": 5}}
    records = [header, {"kind": "session", "started": "2026-01-01T00:00:00+00:00", "time": 1000.0,
                        "remaining": 3}]
    for t in sorted({p[0] for p in POSES}):
        records.append({"kind": "white", "theta_i": t, "rate": [3.0, 2.8, 2.4], "raw": [2000.0] * 3,
                        "spread": [20.0] * 3, "exposure_ms": 600.0, "roi_pixels": 400, "time": 1001.0})
    for i, p in enumerate(POSES):
        records.append({"kind": "sample", "i": i, "pos": [p[0], 0.0, p[2], 0.0], "geometry": p,
                        "f": [0.1, 0.09, 0.08], "raw": [1500.0] * 3, "spread": [15.0] * 3,
                        "exposure_ms": 50.0, "white": [3.0, 2.8, 2.4], "time": 1002.0 + i})
    return records


JOURNAL_COMMANDS = [["capture", "--resume", "{c.capture}"]]


@generator("journals (--resume)")
def journal_cases() -> list[Case]:
    cases = []

    def case(name, lines, valid=False):
        data = b"".join(lines) if isinstance(lines, list) else lines
        cases.append(Case("journals (--resume)", name, JOURNAL_COMMANDS, files={"c.capture.journal": data},
                          subject="c.capture.journal", valid=valid))

    good = journal_records()
    lines = [journal_line(r) for r in good]
    case("valid complete journal", lines, valid=True)
    header = good[0]
    for key in ("plan", "port", "device", "started", "white_reference", "sim"):
        h = {k: v for k, v in header.items() if k != key}
        case(f"header without {key}", [journal_line(h)] + lines[1:])
        for what, v in {"as string": "KESCL VOGM-4", "as number": 7, "as list": [1]}.items():
            if key in ("port", "started") and what == "as string":
                continue                              # any text is a valid port name or time stamp
            case(f"header {key} {what}", [journal_line({**header, key: v})] + lines[1:])
    for what, plan in {"poses of 3 angles": {**header["plan"], "poses": [p[:3] for p in POSES]},
                       "poses as strings": {**header["plan"], "poses": [[str(a) for a in p] for p in POSES]},
                       "no poses": {**header["plan"], "poses": []},
                       "hash mismatch": {**header["plan"], "sha256": "0" * 64},
                       "name as list": {**header["plan"], "name": ["p"]}}.items():
        case(f"plan {what}", [journal_line({**header, "plan": plan})] + lines[1:])
    for what, sim in {"missing seed": {k: v for k, v in header["sim"].items() if k != "seed"},
                      "unknown option": {**header["sim"], "colour": "red"},
                      "seed as string": {**header["sim"], "seed": "0"},
                      "fabric unknown": {**header["sim"], "fabric": "velvet"}}.items():
        case(f"sim {what}", [journal_line({**header, "sim": sim})] + lines[1:])
    case("journal version 2", [journal_line({**header, "journal": 2})] + lines[1:])
    sample_at = next(k for k, r in enumerate(good) if r.get("kind") == "sample")
    sample = good[sample_at]
    for field in ("i", "pos", "geometry", "f", "raw", "spread", "exposure_ms", "white", "time"):
        value = sample[field]
        variants = {"missing": None, "as string": json.dumps(value), "as true": True}
        if isinstance(value, list):
            variants["too short"] = value[:-1]
            variants["negative"] = [-1.0] * len(value)
        else:
            variants["negative"] = -1
        for what, v in variants.items():
            if what == "negative" and field in ("pos", "time"):
                continue                              # negative axis angles and times are valid
            rec = {k: x for k, x in sample.items() if k != field} if v is None else {**sample, field: v}
            edited = list(lines)
            edited[sample_at] = journal_line(rec)
            case(f"sample {field} {what}", edited)
    for what, rec in {"geometry theta 95": {**sample, "geometry": [95.0, 0.0, 30.0, 180.0]},
                      "i out of the plan": {**sample, "i": 7},
                      "i repeated": {**sample, "i": 1},
                      "kind unknown": {**sample, "kind": "teleport"}}.items():
        edited = list(lines)
        edited[sample_at] = journal_line(rec)
        case(f"sample {what}", edited)
    white_at = next(k for k, r in enumerate(good) if r.get("kind") == "white")
    for field in ("theta_i", "rate", "exposure_ms"):
        edited = list(lines)
        edited[white_at] = journal_line({**good[white_at], field: "x"})
        case(f"white {field} as string", edited)
    edited = list(lines)
    edited[2] = edited[2][:-6] + b"*0000\n"
    case("bad checksum mid-file", edited)
    for what, body in {"non-JSON body": b"hello", "JSON list": b"[1,2,3]", "JSON number": b"5",
                       "latin-1 body": '{"kind":"s\xe9"}'.encode("latin-1")}.items():
        edited = list(lines)
        edited[2] = journal_line(None, body)
        case(f"good checksum, {what}", edited)
    case("header only, a record line before it", [lines[1]] + lines)
    for what, data in encoding_variants("c.capture.journal", b"".join(lines).decode()).items():
        if what in ("truncated in half", "NUL bytes"):
            # a torn tail (a crash mid-line; NULs after a power cut) is cut off and the capture resumed
            cases.append(Case("journals (--resume)", f"torn tail: {what}", JOURNAL_COMMANDS,
                              files={"c.capture.journal": data}, subject="c.capture.journal", valid=True))
            continue
        case(what, data)
    cases += file_shapes("journals (--resume)", "c.capture.journal", JOURNAL_COMMANDS)
    return cases


# --- CSVs of samples (import-csv) and directions (eval) -------------------------------------

SAMPLES_CSV = "theta_i,phi_i,theta_o,phi_o,r,g,b\n45,0,45,180,0.5,0.4,0.3\n30,90,60,270,0.2,0.2,0.1\n"
IMPORT = ["import-csv", "{x.csv}", "-o", "{out.capture}"]
EVAL = ["eval", "{m.json}", "--csv", "{x.csv}", "-o", "{out.csv}"]


@generator("CSV (import, eval)")
def csv_cases() -> list[Case]:
    cases = []

    def case(name, text, commands=(IMPORT, EVAL), valid=False):
        data = text.encode() if isinstance(text, str) else text
        cases.append(Case("CSV (import, eval)", name, [list(c) for c in commands],
                          files={"x.csv": data, "m.json": GGX}, subject="x.csv", valid=valid))

    case("valid", SAMPLES_CSV, valid=True)
    case("valid with BOM, comments, blank lines and an extra column",
         "\ufeff# measured\ntheta_i,phi_i,theta_o,phi_o,r,g,b,note\n\n45,0,45,180,0.5,0.4,0.3,a\n",
         valid=True)
    case("valid with capitalised names and a comment between rows",
         "Theta_i,Phi_i,Theta_o,Phi_o,R,G,B\n45,0,45,180,0.5,0.4,0.3\n# next\n30,90,60,270,0.2,0.2,0.1\n",
         valid=True)
    case("valid with BOM and an extra column", "\ufefftheta_i,phi_i,theta_o,phi_o,note\n45,0,45,180,a\n",
         commands=[EVAL], valid=True)
    case("valid value column", "theta_i,phi_i,theta_o,phi_o,value\n45,0,45,180,0.5\n", valid=True)
    lines = SAMPLES_CSV.splitlines()
    for col in range(4):
        names = lines[0].split(",")
        del names[col]
        case(f"missing {lines[0].split(',')[col]}", "\n".join([",".join(names)] + lines[1:]) + "\n")
    case("missing values", "theta_i,phi_i,theta_o,phi_o\n45,0,45,180\n", commands=[IMPORT])
    case("both value and rgb", SAMPLES_CSV.replace(",b\n", ",b,value\n").replace("0.3\n", "0.3,1\n")
         .replace("0.1\n", "0.1,1\n"), commands=[IMPORT])
    for what, (col, cell) in {"theta_i word": (0, "abc"), "theta_i empty": (0, ""), "theta_o NaN": (2, "nan"),
                              "phi_i inf": (1, "inf"), "theta_i 91": (0, "91"), "theta_o -5": (2, "-5"),
                              "phi_o 1e999": (3, "1e999"), "theta_i digit separator": (0, "4_5"),
                              "theta_i hex": (0, "0x2d"), "theta_i comma decimal": (0, '"4,5"'),
                              "theta_i non-ASCII digit": (0, "\u0664\u0665")}.items():
        cells = lines[1].split(",")
        cells[col] = cell
        case(what, "\n".join([lines[0], ",".join(cells)] + lines[2:]) + "\n")
    for what, (col, cell) in {"r negative": (4, "-0.5"), "g NaN": (5, "nan"), "b word": (6, "x"),
                              "phi_i 400": (1, "400")}.items():
        cells = lines[1].split(",")
        cells[col] = cell
        case(what, "\n".join([lines[0], ",".join(cells)] + lines[2:]) + "\n", commands=[IMPORT])
    case("row with fewer cells", SAMPLES_CSV.replace("0.5,0.4,0.3", "0.5,0.4"))
    case("row with more cells", SAMPLES_CSV.replace("0.5,0.4,0.3", "0.5,0.4,0.3,9"))
    case("header only", lines[0] + "\n", commands=[IMPORT])
    case("semicolons", SAMPLES_CSV.replace(",", ";"))
    case("tabs", SAMPLES_CSV.replace(",", "\t"))
    case("200,000 character cell", SAMPLES_CSV.replace("0.5", "0" * 200_000))
    case("2,000 character cell", SAMPLES_CSV.replace("0.5", "0" * 2_000))
    case("unbalanced quote", SAMPLES_CSV.replace("45,0", '"45,0', 1))
    for what, data in encoding_variants("x.csv", SAMPLES_CSV).items():
        if what == "truncated in half":
            continue                                  # may still be a valid CSV
        case(what, data)
    cases += file_shapes("CSV (import, eval)", "x.csv", [IMPORT, EVAL], files={"m.json": GGX})
    return cases


# --- plan files (formats/capture.md, "Plan files") -----------------------------------------

PLAN = "# corpus\n60 0 30 180\n45 90 45 270\n30, 45, 60, 225\n"
CAPTURE = [["capture", "--port", "sim", "--plan", "{p.plan}", "-o", "{out.capture}"]]


@generator("plans")
def plan_cases() -> list[Case]:
    cases = []

    def case(name, text, valid=False):
        data = text.encode() if isinstance(text, str) else text
        cases.append(Case("plans", name, CAPTURE, files={"p.plan": data}, subject="p.plan", valid=valid))

    case("valid", PLAN, valid=True)
    for what, line in {"3 angles": "60 0 30", "5 angles": "60 0 30 180 1", "word": "60 0 thirty 180",
                       "NaN": "60 nan 30 180", "inf": "60 0 inf 180", "theta_i 91": "91 0 30 180",
                       "theta_o -1": "60 0 -1 180", "digit separator": "6_0 0 30 180",
                       "hex": "0x3c 0 30 180", "repeat of line 2": "60 0 30 180",
                       "repeat after mod 360": "60 360 30 540",
                       "closer than 0.001 degrees": "60 0.0004 30 180.0004",
                       "non-ASCII digits": "\u0666\u0660 0 30 180", "1e999": "1e999 0 30 180"}.items():
        case(what, PLAN + line + "\n")
    case("comments only", "# nothing\n\n# here\n")
    case("500,000 character line", PLAN + "1" * 500_000 + "\n")
    for what, data in encoding_variants("p.plan", PLAN).items():
        if what == "truncated in half":
            continue
        case(what, data)
    cases += file_shapes("plans", "p.plan", CAPTURE)
    return cases
