"""rosbag2 files written with ``rosbags``: one bag appears at its path only when it is complete.

The simulator and the collector node write their bags here: Jazzy's message
definitions, bag version 9, mcap (with CRCs) or sqlite3 storage, optionally zstd.
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vidpred_ros.fileio import atomic_write

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def staging_folder(out: Path) -> Path:
    """Where the bag ``out`` is written until it is complete; what a killed writer left there is stale."""
    return out.with_name(f".{out.name}.partial")


class StagedBag:
    """A rosbag2 being written in a staging folder: ``commit`` renames it to ``out`` when it is complete,
    ``discard`` leaves nothing. As a context manager: the open Writer, committed when the block ends without
    an error, discarded when it raises (KeyboardInterrupt included).

    ``compress`` uses zstd: chunk compression inside mcap ("storage" mode), or
    per-message compression with sqlite3, as ``ros2 bag record`` would.
    """

    def __init__(self, out: Path, storage: str = "mcap", compress: bool = False):
        self.out, self.storage, self.compress = Path(out), storage, compress
        # Written inside a staging folder so that the bag's own file is named after ``out``.
        self.staging = staging_folder(self.out)
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging.mkdir(parents=True)
        self.writer = Writer(self.staging / self.out.name, version=9, storage_plugin=STORAGES[storage])
        if compress:
            self.writer.set_compression(CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE,
                                        CompressionFormat.ZSTD)
        try:
            self.writer.open()
        except BaseException:
            self.discard()
            raise

    def commit(self) -> Path:
        try:
            self.writer.close()
            tmp = self.staging / self.out.name
            if self.storage == "mcap":
                for mcap in tmp.glob("*.mcap"):
                    add_crcs(mcap, self.compress)
            tmp.rename(self.out)
            self.staging.rmdir()
        except BaseException:
            self.discard()
            raise
        return self.out

    def discard(self) -> None:
        with contextlib.suppress(Exception):
            self.writer.close()
        shutil.rmtree(self.staging, ignore_errors=True)

    def __enter__(self) -> Writer:
        return self.writer

    def __exit__(self, kind, error, trace) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


def add_crcs(path: Path, compress: bool) -> None:
    """Rewrite an mcap file with chunk and data-section CRCs, record for record.

    rosbags writes CRC 0 (no check), so a flipped bit would convert into different
    data with no error; readers, rosbags' included, check CRCs that are there. The
    ``mcap`` library writes them; schemas, channels, messages (with their times and
    sequence numbers) and metadata records (rosbag2's own included) are copied.
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    def write(tmp: Path) -> None:
        with open(path, "rb") as source, open(tmp, "wb") as target:
            writer = McapWriter(target, compression=CompressionType.ZSTD if compress else CompressionType.NONE,
                                enable_crcs=True, enable_data_crcs=True)
            writer.start(profile="ros2", library="vidpred_ros")
            schemas, channels = {}, {}
            for record in StreamReader(source, skip_magic=False).records:
                if isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channels:
                    channels[record.id] = writer.register_channel(record.topic, record.message_encoding,
                                                                  schemas.get(record.schema_id, 0), record.metadata)
                elif isinstance(record, Message):
                    writer.add_message(channels[record.channel_id], record.log_time, record.data,
                                       record.publish_time, record.sequence)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
            writer.finish()

    atomic_write(path, write)
