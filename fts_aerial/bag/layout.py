"""The rosbag2 layout around MCAP files: bag directories, ``metadata.yaml`` and offered QoS.

A bag is named in one of three ways:

- an ``.mcap`` file (what the recorder and ``fts-sim --mcap`` write),
- a rosbag2 bag directory: ``metadata.yaml`` (key ``rosbag2_bagfile_information``, storage
  ``mcap``) naming its files in ``relative_file_paths``,
- a directory without ``metadata.yaml`` holding ``.mcap`` files (a run directory of
  ``fts-bringup --record``, with its ``run.mcap``): those files, in name order.

``metadata.yaml`` has the text rosbag2 (Jazzy, version 9) writes, which is also the
``serialized_metadata`` of the ``rosbag2`` metadata record inside the MCAP file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any, Sequence

import yaml

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.scan import MAGIC

__all__ = ['BagFiles', 'TopicCount', 'bag_files', 'rosbag2_metadata', 'qos_profiles',
           'qos_summary', 'METADATA_FILE']

METADATA_FILE = 'metadata.yaml'
ROSBAG2_VERSION = 9

# rosbag2 before Jazzy stored the policies as rmw enum values
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}


@dataclass(frozen=True)
class BagFiles:
    """The MCAP files of a bag and, for a bag directory, its ``metadata.yaml`` content."""

    path: Path
    files: tuple[Path, ...]
    metadata: dict[str, Any] | None


def _is_mcap(path: Path) -> bool:
    try:
        with open(path, 'rb') as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError as exc:
        raise BagError(str(path), f'cannot open: {exc.strerror}') from exc


def _read_metadata(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise BagError(str(path), f'cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise BagError(str(path), f'not YAML: {exc}') from exc
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(str(path), 'no rosbag2_bagfile_information mapping: not a rosbag2 '
                       'metadata file')
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagError(str(path), f'storage_identifier is {storage!r}; only mcap bags are read')
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not files or \
            not all(isinstance(f, str) for f in files):
        raise BagError(str(path), 'relative_file_paths must be a non-empty list of file names')
    return info


def bag_files(path: str | Path) -> BagFiles:
    """The MCAP files of the bag ``path`` (a file or a directory); BagError if there are none."""
    path = Path(path)
    if not path.exists():
        raise BagError(str(path), 'no such file or directory')
    if path.is_dir():
        meta_path = path / METADATA_FILE
        if meta_path.is_file():
            info = _read_metadata(meta_path)
            # as rosbag2 and rosbags: the names, relative to the bag directory
            files = tuple(path / PurePath(name).name for name in info['relative_file_paths'])
            missing = [f.name for f in files if not f.is_file()]
            if missing:
                raise BagError(str(meta_path), f'names files that are not there: '
                               f'{", ".join(missing)}')
        else:
            info = None
            files = tuple(sorted(p for p in path.glob('*.mcap') if p.is_file()))
            if not files:
                raise BagError(str(path), f'not a bag: no {METADATA_FILE} and no .mcap file')
    elif path.is_file():
        info, files = None, (path,)
    else:
        raise BagError(str(path), 'not a file or a directory')
    for f in files:
        if not _is_mcap(f):
            raise BagError(str(f), 'not an MCAP file (no MCAP magic at the start)')
    return BagFiles(path, files, info)


def qos_profiles(text: str) -> list[dict[str, Any]]:
    """The offered QoS profiles of ``offered_qos_profiles`` text, policies as names.

    Each profile: ``reliability``, ``durability``, ``history`` (names as rosbag2 Jazzy writes
    them; older bags' enum values are mapped) and ``depth``. Empty text gives no profile; text
    that is not a YAML list of mappings raises ValueError.
    """
    if not text.strip():
        return []
    data = yaml.safe_load(text)
    if not isinstance(data, list) or not all(isinstance(p, dict) for p in data):
        raise ValueError('offered_qos_profiles is not a list of QoS profiles')

    def name(value: Any, names: dict[int, str]) -> str:
        return names.get(value, str(value)) if isinstance(value, int) else str(value)
    return [{'reliability': name(p.get('reliability'), _RELIABILITY),
             'durability': name(p.get('durability'), _DURABILITY),
             'history': name(p.get('history'), _HISTORY),
             'depth': p.get('depth')} for p in data]


def qos_summary(profiles: Sequence[dict[str, Any]]) -> str:
    """One line for the profiles of a topic: ``reliable, volatile, keep_last, depth 10``."""
    if not profiles:
        return 'none stored'
    return '; '.join(f'{p["reliability"]}, {p["durability"]}, {p["history"]}, depth {p["depth"]}'
                     for p in profiles)


@dataclass(frozen=True)
class TopicCount:
    """One topic's line of ``topics_with_message_count``."""

    name: str
    type_name: str
    serialization_format: str
    offered_qos_profiles: str
    type_description_hash: str
    count: int


@dataclass(frozen=True)
class FileCount:
    """One file's entry of ``files``: its name, first message [ns], duration [ns], count."""

    name: str
    start_ns: int
    duration_ns: int
    count: int


def rosbag2_metadata(files: Sequence[FileCount], topics: Sequence[TopicCount], *,
                     custom_data: dict[str, str] | None = None) -> dict[str, Any]:
    """The ``metadata.yaml`` mapping rosbag2 (Jazzy, version 9) writes for an MCAP bag.

    Duration = last log_time - first log_time [ns] over all files (0 without messages).
    """
    counted = [f for f in files if f.count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.start_ns + f.duration_ns for f in counted), default=0)
    return {'rosbag2_bagfile_information': {
        'version': ROSBAG2_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type_name,
                                'serialization_format': t.serialization_format,
                                'offered_qos_profiles': t.offered_qos_profiles,
                                'type_description_hash': t.type_description_hash},
             'message_count': t.count} for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.name for f in files],
        'files': [{'path': f.name,
                   'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                   'duration': {'nanoseconds': f.duration_ns}, 'message_count': f.count}
                  for f in files],
        'custom_data': dict(custom_data or {}),
        'ros_distro': 'jazzy',
    }}
