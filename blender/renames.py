"""Renamed bones: the binding follows them the way Blender follows them in the actions it
animates.

Renaming a bone makes Blender rename the F-curve paths (``pose.bones["Old"]...``) and
channel groups of the actions the armature plays: the output action (or the source, when
it was assigned back by hand), not the other one, which only the binding and a fake user
hold. That action's channels, aligned with the played action's, are the record of the
rename: a channel that is the same property of another bone is that bone renamed. The
other action's paths and groups are then renamed alike (key values untouched), and so
are the bone names the binding's settings hold.
"""

from __future__ import annotations

import difflib
import re
from collections import defaultdict

import bpy

from . import io

_BONE_PATH = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\](.*)$', re.DOTALL)

Channel = tuple[str | None, str, int]  # (bone or None, rest of the path, array index)


def _channel(fcurve) -> Channel:
    match = _BONE_PATH.match(fcurve.data_path)
    if match is None:
        return None, fcurve.data_path, fcurve.array_index
    return bpy.utils.unescape_identifier(match.group(1)), match.group(2), fcurve.array_index


def _channels(bag) -> list[Channel]:
    return [_channel(fcurve) for fcurve in bag.fcurves] if bag is not None else []


def _listed(names: str) -> list[str]:
    return [name.strip() for name in names.split(",") if name.strip()]


def needed_names(settings) -> set[str]:
    """The bone names the binding's settings hold (motion bone, foot bones, locked leg
    bones, contact rows)."""
    names = {settings.fitted_bone, settings.bone}
    names.update(_listed(settings.foot_bones), _listed(settings.locked_bones))
    names.update(row.foot for row in settings.contacts)
    names.discard("")
    return names


def names_missing(ob, contact_feet=None) -> bool:
    """Whether a bone the binding solves with is not in the armature (cheap: names only;
    ``contact_feet``, the contact rows' foot names when the caller knows them: the rows
    are then not read)."""
    settings = ob.mocap_path
    bones = ob.data.bones
    if contact_feet is None:
        contact_feet = {row.foot for row in settings.contacts}
    return (settings.fitted_bone not in bones
            or any(name not in bones for name in _listed(settings.locked_bones))
            or any(foot not in bones for foot in contact_feet))


def _played(ob):
    """The binding's action Blender renames on a bone rename (the one the armature plays,
    directly or in an NLA strip) and the other one, or (None, None) when it plays neither."""
    settings = ob.mocap_path
    source, output = settings.source_action, settings.output_action
    data = ob.animation_data
    if data is None:
        return None, None
    actions = [data.action] + [strip.action for track in data.nla_tracks
                               for strip in track.strips]
    for played, other in ((output, source), (source, output)):
        if played is not None and other is not None and played in actions:
            return played, other
    return None, None


def _pairs(stale: list[Channel], current: list[Channel]) -> list[tuple[str, str]]:
    """(old, new) bone names of the channels that are the same property in both lists,
    aligned in order, under another bone name. Channels added or removed on either side
    elsewhere do not shift the alignment (difflib's matching blocks)."""
    matcher = difflib.SequenceMatcher(None, stale, current, autojunk=False)
    pairs = []
    for tag, i1, i2, j1, j2 in matcher.get_opcodes():
        if tag != "replace":
            continue  # equal, or channels only one side has
        j = j1  # pair the block's channels in order, property by property
        for bone, rest, index in stale[i1:i2]:
            for k in range(j, j2):
                new_bone, new_rest, new_index = current[k]
                if (rest, index) == (new_rest, new_index):
                    if bone is not None and new_bone is not None and bone != new_bone:
                        pairs.append((bone, new_bone))
                    j = k + 1
                    break
    return pairs


def renamed_bones(stale: list[Channel], current: list[Channel], bones) -> tuple[
        dict[str, str], dict[str, str]]:
    """Old -> new names of the bones renamed since ``stale`` was ``current``'s twin, and
    old name -> why its new name cannot be told.

    A rename is certain when every aligned channel of the old name says the same new name,
    that name is a bone of the armature, no other old name says it, and the old name is
    gone (or renamed itself: a swap). It cannot be told when the channels disagree, or
    when ``stale`` already animates the new name (two sets of channels would drive it).
    """
    votes: dict[str, set[str]] = defaultdict(set)
    for old, new in _pairs(stale, current):
        votes[old].add(new)
    targets = {new for news in votes.values() for new in news}
    stale_bones = {bone for bone, _rest, _index in stale if bone is not None}
    mapping: dict[str, str] = {}
    unclear: dict[str, str] = {}
    for old, news in votes.items():
        live = sorted(new for new in news if new in bones)
        if not live or (old in bones and old not in targets):
            continue  # not a rename to a bone of the armature: channels edited
        if len(live) > 1:
            unclear[old] = f"its channels name {' and '.join(map(repr, live))}"
            continue
        mapping[old] = live[0]
    by_new: dict[str, list[str]] = defaultdict(list)
    for old, new in mapping.items():
        by_new[new].append(old)
    for new, olds in by_new.items():
        if len(olds) > 1:
            for old in olds:
                unclear[old] = f"{' and '.join(map(repr, sorted(olds)))} both became {new!r}"
                del mapping[old]
        elif new in stale_bones and new not in mapping:
            unclear[olds[0]] = (f"the take already has channels of {new!r}, so two sets "
                                "would drive it")
            del mapping[olds[0]]
    return mapping, unclear


def _rename_channels(bag, mapping: dict[str, str]) -> None:
    """Rename the paths and groups of ``bag``'s channels as Blender does on a bone rename:
    ``pose.bones["old"]`` becomes ``pose.bones["new"]``, the keys stay as they are.
    All at once, so that a swap of two names comes out right."""
    for fcurve in bag.fcurves:
        match = _BONE_PATH.match(fcurve.data_path)
        if match is None:
            continue
        new = mapping.get(bpy.utils.unescape_identifier(match.group(1)))
        if new is not None:
            fcurve.data_path = f'pose.bones["{bpy.utils.escape_identifier(new)}"]{match.group(2)}'
    groups = [group for group in bag.groups if group.name in mapping]
    finals = [mapping[group.name] for group in groups]
    for number, group in enumerate(groups):  # through names of no bone: no clash midway
        group.name = f"\x01mocap_path_renaming_{number}"
    for group, final in zip(groups, finals):
        group.name = final


def _rename_settings(settings, mapping: dict[str, str]) -> None:
    """The bone names in the settings, renamed (item assignment: no update callbacks run;
    the caller re-solves once)."""
    def renamed(names: str) -> str:
        return ",".join(mapping.get(name, name) for name in _listed(names))

    for key in ("fitted_bone", "bone"):
        if getattr(settings, key) in mapping:
            settings[key] = mapping[getattr(settings, key)]
    for key in ("foot_bones", "locked_bones"):
        if any(name in mapping for name in _listed(getattr(settings, key))):
            settings[key] = renamed(getattr(settings, key))
    for row in settings.contacts:
        if row.foot in mapping:
            row["foot"] = mapping[row.foot]


def _other_users(ob, action) -> list:
    """Objects other than ``ob`` that play ``action`` or whose binding holds it as its
    source."""
    users = []
    for other in bpy.data.objects:
        if other == ob:
            continue
        data = other.animation_data
        played = data is not None and (data.action == action or any(
            strip.action == action for track in data.nla_tracks for strip in track.strips))
        bound = other.type == "ARMATURE" and other.mocap_path.source_action == action
        if played or bound:
            users.append(other)
    return users


def follow(ob) -> list:
    """Follow the bones of ``ob`` renamed since the binding last saw them: the action
    Blender did not rename gets its paths renamed alike, and the binding's settings the
    new names. Returns the armatures whose binding changed (their caches are stale).

    Raises ``MotionError``, saying what to do, when a bone the settings name is gone and
    its new name cannot be told; the renames that are certain are made all the same.
    """
    settings = ob.mocap_path
    bones = ob.data.bones
    played, other = _played(ob)
    mapping: dict[str, str] = {}
    unclear: dict[str, str] = {}
    if played is not None:
        slot = settings.source_slot
        played_bag = io.channelbag(played, played.slots.get(slot) if slot else None)
        other_bag = io.channelbag(other, other.slots.get(slot) if slot else None)
        mapping, unclear = renamed_bones(_channels(other_bag), _channels(played_bag), bones)
    changed = []
    if mapping:
        holders = _other_users(ob, other) if other == settings.source_action else []
        kept = [(holder, old) for holder in holders if holder.type == "ARMATURE"
                for old in mapping if old in holder.data.bones]
        if kept:
            holder, old = kept[0]
            raise io.MotionError(
                f"bone {old!r} of {ob.name!r} was renamed {mapping[old]!r}, but "
                f"{holder.name!r} also plays or binds the take {other.name!r} and keeps "
                f"{old!r}: rename it there too, or rename it back here")
        _rename_channels(other_bag, mapping)
        for armature in [ob] + holders:
            if armature.type == "ARMATURE" and armature.mocap_path.is_bound:
                _rename_settings(armature.mocap_path, mapping)
                changed.append(armature)
    # (the Bone setting is the next fit's: Fit Path checks it)
    wanted = needed_names(settings) - {settings.bone} | {settings.fitted_bone}
    lost = [name for name in sorted(wanted)
            if name not in bones and (name == settings.fitted_bone or name in unclear)]
    if lost:
        raise io.MotionError(_lost_message(ob, lost, unclear, played))
    return changed


def _lost_message(ob, lost: list[str], unclear: dict[str, str], played) -> str:
    names = ", ".join(map(repr, lost))
    one = len(lost) == 1
    bones, them, are = (f"bone {names}", "it", "is") if one else (f"bones {names}", "them",
                                                                  "are")
    their = "its new name" if one else "their new names"
    if any(name in unclear for name in lost):
        why = "; ".join(f"{name!r}: {unclear[name]}" for name in lost if name in unclear)
        return (f"{bones} of {ob.name!r} {'was' if one else 'were'} renamed, and {their} "
                f"cannot be told ({why}): rename {them} back, then rename one at a time, "
                "to a name no other channel uses")
    if played is None:
        return (f"{bones} {are} not in {ob.name!r} any more, and {their} cannot be told "
                f"({ob.name!r} played neither the path's output nor its source when "
                f"{'it was' if one else 'they were'} renamed): rename {them} back to {names}")
    return (f"{bones} {are} not in {ob.name!r} any more (deleted, or renamed while it "
            f"played another action?): Undo (Ctrl+Z), or rename a bone back to {lost[0]!r}")
