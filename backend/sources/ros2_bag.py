"""Where a ROS 2 bag's data is, and which of its topics carry what the import needs.

A bag is either one ``.mcap`` file or the folder ``ros2 bag record -s mcap`` writes
(``metadata.yaml`` beside ``NAME_0.mcap``, ``NAME_1.mcap``... when split). Topics are picked
by message type: ``AUTO`` takes the one topic of the role's type, so a bag with its IMU on
``/imu`` imports without flags; when several topics share a type the refusal names them and
the flag that chooses. A topic given by name must exist and carry the role's type.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path, PurePath

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from backend.recording.errors import MissingTopicError, NotMcapError, RecordingError

AUTO = "auto"

IMU_TYPE = "sensor_msgs/msg/Imu"
JOINT_TYPE = "sensor_msgs/msg/JointState"
BATTERY_TYPE = "sensor_msgs/msg/BatteryState"
ROLE_TYPES = {"imu": IMU_TYPE, "joint": JOINT_TYPE, "battery": BATTERY_TYPE}
OPTIONAL_ROLES = frozenset({"battery"})


def _split_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)


def listed_files(bag: Path) -> list[str] | None:
    """The file names a rosbag2 folder's metadata.yaml lists (``relative_file_paths``), or
    None when it has none that reads (then every .mcap file of the folder is the bag)."""
    meta = bag / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        data = YAML(typ="safe").load(meta.read_text(encoding="utf-8"))
        paths = data["rosbag2_bagfile_information"]["relative_file_paths"]
        # rosbag2 lists names beside metadata.yaml (rosbags' reader reads the base names too)
        names = [PurePath(str(x)).name for x in paths]
        return names or None  # an empty list lists nothing: every .mcap is the bag
    except (YAMLError, UnicodeDecodeError, OSError, KeyError, TypeError):
        return None


def bag_files(bag: Path) -> list[Path]:
    """The MCAP files of ``bag`` (a file, or a rosbag2 folder's files in split order): those
    its metadata.yaml lists, when it lists them (another .mcap left in the folder, say an old
    backup, is not the bag: read in, it would blend two runs), else every .mcap file.

    Raises NotMcapError naming what the folder holds when it has no ``.mcap`` file, or one
    that metadata.yaml lists is missing.
    """
    if not bag.is_dir():
        return [bag]
    files = sorted((p for p in bag.iterdir() if p.suffix == ".mcap" and p.is_file()),
                   key=_split_index)
    listed = listed_files(bag)
    if listed is not None and files:
        missing = [n for n in listed if not (bag / n).is_file()]
        if missing:
            raise NotMcapError(f"ROS 2 bag {bag}: its metadata.yaml lists {', '.join(missing)}, "
                               "which the folder does not hold")
        files = [p for p in files if p.name in listed]
    if files:
        return files
    if any(p.suffix == ".db3" for p in bag.iterdir()):
        raise NotMcapError(
            f"ROS 2 bag {bag} is stored as sqlite3 (.db3); gaitwise reads MCAP bags: record "
            "with `ros2 bag record -s mcap` or convert with `ros2 bag convert`")
    held = ", ".join(sorted(p.name for p in bag.iterdir())[:8]) or "nothing"
    what = "a ROS 2 bag folder without its .mcap file" if (bag / "metadata.yaml").exists() \
        else "a directory"
    raise NotMcapError(
        f"ROS 2 bag {bag} is {what} (it holds {held}); give a .mcap file or the folder "
        "`ros2 bag record -s mcap` wrote")


def unlisted_files(bag: Path) -> list[str]:
    """The .mcap files of a rosbag2 folder that its metadata.yaml does not list (not read)."""
    listed = listed_files(bag) if bag.is_dir() else None
    if listed is None:
        return []
    return sorted(p.name for p in bag.iterdir()
                  if p.suffix == ".mcap" and p.is_file() and p.name not in listed)


def _same_type(a: str, b: str) -> bool:
    return a.replace("/msg/", "/") == b.replace("/msg/", "/")


def _listing(found: Mapping[str, str]) -> str:
    return ", ".join(f"{t} ({ty})" for t, ty in sorted(found.items())) or "none"


def pick_topics(found: Mapping[str, str], wanted: Mapping[str, str | None], *, bag: Path
                ) -> tuple[dict[str, str], list[str]]:
    """Role -> topic for every role asked for, and notes on what was picked.

    Parameters
    ----------
    found : mapping of str to str
        Every topic of the bag and its message type.
    wanted : mapping of str to str or None
        Role ("imu", "joint", "battery") -> a topic name, ``AUTO`` (the one topic of the
        role's type) or None (role not wanted).

    Raises MissingTopicError / RecordingError naming the bag's topics and the flag to use.
    """
    picked: dict[str, str] = {}
    notes: list[str] = []
    for role, topic in wanted.items():
        if topic is None:
            if role in OPTIONAL_ROLES:
                notes.append("no battery topic: battery_v and battery_a are 0")
            elif role == "joint":
                notes.append("no joint topic (an IMU-only import): every leg angle and "
                             "motor current is 0")
            continue
        expected = ROLE_TYPES[role]
        if topic == AUTO:
            of_type = sorted(t for t, ty in found.items() if _same_type(ty, expected))
            if len(of_type) == 1:
                picked[role] = of_type[0]
                continue
            if not of_type and role in OPTIONAL_ROLES:
                notes.append(f"no battery topic (no {expected} in the bag): battery_v and "
                             "battery_a are 0")
                continue
            if not of_type:
                raise MissingTopicError(
                    f"ROS 2 bag {bag} has no {expected} topic; topics in the bag: "
                    f"{_listing(found)}. Name yours with --{role}-topic"
                    + (", or give --joint-topic none to import the IMU alone (a wheeled or "
                       "IMU-only robot)" if role == "joint" else ""))
            raise RecordingError(
                f"ROS 2 bag {bag} has {len(of_type)} {expected} topics: "
                f"{', '.join(of_type)}; choose one with --{role}-topic")
        if topic not in found:
            raise MissingTopicError(
                f"ROS 2 bag {bag} has no {role} topic {topic!r}; topics in the bag: "
                f"{_listing(found)}. Map yours with --{role}-topic")
        if not _same_type(found[topic], expected):
            raise RecordingError(
                f"{role} topic {topic} carries {found[topic]}, expected {expected}")
        picked[role] = topic
    return picked, notes
