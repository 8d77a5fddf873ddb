"""`rig export LOG out.parquet`: a log as a columnar archive for analysts (pyarrow).

OUT is a folder, a Parquet dataset of one file a topic (`sensors.parquet`,
`loop_timing.parquet`, `can_rx.parquet`, ...), each zstd-compressed, written a chunk of
the log at a time (memory does not grow with the log) and readable by pandas, polars,
DuckDB and Spark alike. A split log's run exports as one dataset: each topic's file holds
the messages of all its files in order.

Lossless: every message of a decodable topic is a row, with its log time in ns
(`log_time_ns`, int64, exactly as logged) and, where the run records its wall-clock start,
`log_time_utc` (timestamp[ns, UTC]: start_utc + (log time - log_time_at_start_s)); integers stay
int64, numbers float64 (a value the log holds as null or non-finite is NaN), booleans and
strings as they are, and the CAN frames of a cycle a list of structs (id, data, accepted,
fault). The run's metadata rides in every file's key-value metadata: rig.run,
rig.provenance, rig.versions (JSON objects) and rig.config (the configuration documents,
DBC included), and rig.topic (the topic's MCAP name).

The dataset is written beside OUT under a temporary name and takes OUT's name only when
complete; an earlier export at OUT is replaced then, never before.
"""
import os
import shutil
from pathlib import Path

import orjson

from rig.errors import RigInputError
from rig.outputs import partial_name, progress_bar

PA_KINDS = {"int": "int64", "float": "float64", "bool": "bool_", "str": "string"}


def file_name(topic):
    """sensors.parquet for /rig/sensors, can_rx.parquet for /can/rx."""
    parts = [p for p in topic.strip("/").split("/") if p]
    if parts and parts[0] == "rig":
        parts = parts[1:]
    name = "_".join(parts) or "topic"
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) + ".parquet"


def key_value_metadata(log, topic):
    meta = {"rig.topic": topic, "rig.source": log.path.name}
    for name in ("rig.run", "rig.provenance", "rig.versions", "rig.config", "rig.segments"):
        if name in log.metadata:
            meta[name] = orjson.dumps(log.metadata[name]).decode()
    return {k.encode(): v.encode() for k, v in meta.items()}


def _check_out(out_path):
    out_path = Path(out_path)
    if out_path.name in ("", ".", ".."):
        raise RigInputError("OUT", f"{str(out_path)!r} is not a folder name")
    if out_path.exists() and not (out_path.is_dir() and not out_path.is_symlink()
                                  and _is_dataset(out_path)):
        raise RigInputError("OUT", f"{out_path} exists and is not an earlier Parquet export "
                                   f"of a rig log: not replaced")
    if not out_path.parent.is_dir():
        raise RigInputError("OUT", f"{out_path.parent} is not a folder")
    return out_path


def _is_dataset(folder):
    """Whether folder holds an export of this module's and nothing else: Parquet files,
    each naming its topic in its metadata (an empty folder loses nothing either)."""
    import pyarrow.parquet as pq
    for p in folder.iterdir():
        if p.suffix != ".parquet" or not p.is_file() or p.is_symlink():
            return False
        try:
            meta = pq.read_schema(p).metadata or {}
        except Exception:          # pyarrow's ArrowInvalid, OSError: not a Parquet file
            return False
        if b"rig.topic" not in meta:
            return False
    return True


def write_parquet(log_path, out_path, progress=False):
    """Export the log at log_path (a file or a split log's run) to the dataset out_path;
    returns a summary: the files, their rows and bytes, the topics left out (not
    decodable) and the damage read past."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from rig.logs.channels import date_offset_ns
    from rig.logs.columns import open_log
    out_path = _check_out(out_path)
    log = open_log(log_path)
    offset_ns = date_offset_ns(log)
    temp = partial_name(out_path)
    if temp.is_dir() and not temp.is_symlink() and _is_dataset(temp):
        shutil.rmtree(temp)             # what an export that was killed left
    try:
        temp.mkdir()
    except OSError as exc:
        raise RigInputError("OUT", f"{temp}: {exc.strerror}") from None
    written, skipped = [], []
    total = sum(t.count for t in log.topics.values() if t.decodable)
    bar = progress_bar(f"export {out_path.name}", total, unit="msg") if progress else None
    try:
        for name, topic in log.topics.items():
            if not topic.decodable:
                skipped.append({"topic": name, "encoding": topic.encoding})
                continue
            path = temp / file_name(name)
            if path.exists():
                raise RigInputError(log.path, f"topics {name} and another both export as "
                                              f"{path.name}")
            rows = _write_topic(pa, pq, log, name, path, offset_ns, bar)
            written.append({"topic": name, "file": path.name, "rows": rows,
                            "bytes": path.stat().st_size})
        _commit(temp, out_path)
    except BaseException:
        shutil.rmtree(temp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return {"format": "parquet", "path": str(out_path), "files": written,
            "skipped": skipped, "damage": len(log.damage),
            "bytes": sum(f["bytes"] for f in written)}


def _write_topic(pa, pq, log, name, path, offset_ns, bar):
    topic = log.topic(name)
    fields = topic.fields
    clash = [f for f in fields if f in ("log_time_ns", "log_time_utc")]
    if clash:
        raise RigInputError(log.path, f"{name} has a field {clash[0]!r}, the name of the "
                                      f"archive's own time column: not exported")
    kinds = dict(zip(topic.fields, topic.kinds))
    writer = None
    types = {}
    rows = 0
    try:
        for block in log.blocks(name):
            arrays = [pa.array(block.t_ns, type=pa.int64())]
            names = ["log_time_ns"]
            if offset_ns is not None:
                arrays.append(pa.array(block.t_ns + offset_ns, type=pa.int64())
                              .cast(pa.timestamp("ns", tz="UTC")))
                names.append("log_time_utc")
            for f in fields:
                arrays.append(_column(pa, log, name, f, kinds.get(f, "any"),
                                      block.columns[f], types))
                names.append(f)
            table = pa.Table.from_arrays(arrays, names=names)
            if writer is None:
                schema = table.schema.with_metadata(key_value_metadata(log, name))
                writer = pq.ParquetWriter(path, schema, compression="zstd")
            try:
                table = table.cast(writer.schema)
            except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError) as exc:
                raise RigInputError(log.path, f"{name}: a field changes type within the log "
                                              f"({exc}): not one Parquet table") from None
            writer.write_table(table)
            rows += len(block)
            if bar is not None:
                bar.update(len(block))
        if writer is None:        # no message: an empty table of the topic's columns
            schema = pa.schema([("log_time_ns", pa.int64())] +
                               ([("log_time_utc", pa.timestamp("ns", tz="UTC"))]
                                if offset_ns is not None else []) +
                               [(f, getattr(pa, PA_KINDS.get(kinds.get(f), "string"))())
                                for f in fields],
                               metadata=key_value_metadata(log, name))
            writer = pq.ParquetWriter(path, schema, compression="zstd")
    finally:
        if writer is not None:
            writer.close()
    return rows


JSON_ARROW = {"integer": "int64", "number": "float64", "string": "string",
              "boolean": "bool_"}


def arrow_type(pa, prop):
    """The Arrow type of a JSON schema property: its primitive, or a list of them, or a
    list of structs of them (a cycle's CAN frames); None where the schema does not say."""
    if not isinstance(prop, dict):
        return None
    t = prop.get("type")
    if t in JSON_ARROW:
        return getattr(pa, JSON_ARROW[t])()
    if t == "object" and isinstance(prop.get("properties"), dict) and prop["properties"]:
        fields = [(k, arrow_type(pa, v)) for k, v in prop["properties"].items()]
        return pa.struct(fields) if all(ft is not None for _, ft in fields) else None
    if t == "array":
        item = prop.get("items")
        if isinstance(item, dict) and item.get("type") == "object" \
                and isinstance(item.get("properties"), dict) and item["properties"]:
            fields = [(k, arrow_type(pa, v)) for k, v in item["properties"].items()]
            if all(ft is not None for _, ft in fields):
                return pa.list_(pa.struct(fields))
            return None
        inner = arrow_type(pa, item)
        return pa.list_(inner) if inner is not None else None
    return None


def _column(pa, log, topic, field, kind, values, types):
    """One block's column as an Arrow array: a NumPy column as it is (int64, float64,
    bool); an object column of the type its JSON schema gives it (strings, a cycle's
    frames as a list of structs), else each value as JSON text (a foreign log's field of
    no declared type: lossless, and one type whatever the values)."""
    if values.dtype != object:
        return pa.array(values)
    want = types.get(field)
    if want is None:
        want = types[field] = arrow_type(pa, log.topic(topic).props.get(field)) or \
            pa.string()
        if want == pa.string() and kind != "str":
            types[field] = want = "json"
    if want == "json":
        import orjson
        return pa.array([None if v is None else orjson.dumps(v).decode()
                         for v in values.tolist()], type=pa.string())
    try:
        return pa.array(values.tolist(), type=want)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError) as exc:
        raise RigInputError(log.path, f"{topic} {field}: a value that is not what its "
                                      f"schema says ({exc})") from None


def _commit(temp, out_path):
    """The complete dataset at temp takes out_path's name; an earlier export there is
    moved aside first and removed only after."""
    aside = None
    if out_path.exists():
        aside = partial_name(out_path.with_name(out_path.name + ".old"))
        os.rename(out_path, aside)
    try:
        os.rename(temp, out_path)
    except OSError:
        if aside is not None:
            os.rename(aside, out_path)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
