"""Poles: the reference map's poles by type (utility, lamp, sign, tree trunks come later), their
presence per session, attachments (cross-arms, lamp heads, signs) and head-height boxes, meshed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl.twin import layout
from spl.twin.meshes import CLASS_ID, MATERIAL_ID
from spl.twin.objects.context import Placement

if TYPE_CHECKING:  # annotations only
    from spl.config import TwinConfig


def _pole_presence(cfg: TwinConfig, rng: np.random.Generator, n_poles: int, n_sessions: int) -> np.ndarray:
    """(poles, sessions) presence: at each session k > 0 a share of the poles not changed before
    changes, half removed from k on, half added at k (absent before)."""
    presence = np.ones((n_poles, n_sessions), bool)
    unchanged = np.arange(n_poles)
    for k in range(1, n_sessions):
        n_change = min(int(round(cfg.session_value("pole_change_fraction", k) * n_poles)), len(unchanged))
        changed = rng.choice(unchanged, n_change, replace=False)
        half = n_change // 2
        presence[changed[:half], k:] = False  # removed from session k on
        presence[changed[half:], :k] = False  # added at session k
        unchanged = np.setdiff1d(unchanged, changed)
    return presence


def place_poles(p: Placement, poles_raw: np.ndarray) -> pd.DataFrame:
    """The real poles: a type and size drawn for each, a few present in one session only."""
    cfg, rng = p.cfg, p.rng
    n_poles = len(poles_raw)
    shares = np.asarray(cfg.pole_type_shares, float)
    types = rng.choice(len(layout.POLE_TYPES), n_poles, p=shares / shares.sum())
    radius = np.empty(n_poles)
    height = np.empty(n_poles)
    for t, name in enumerate(layout.POLE_TYPES):
        m = types == t
        (r0, r1), (h0, h1), _ = layout.POLE_DIMENSIONS[name]
        radius[m] = rng.uniform(r0, r1, m.sum())
        height[m] = rng.uniform(h0, h1, m.sum())
    z_base = p.terrain.height(poles_raw[:, :2])
    presence = _pole_presence(cfg, rng, n_poles, len(p.sessions))
    poles = pd.DataFrame(
        {
            "pole_id": np.arange(1, n_poles + 1),
            "x": poles_raw[:, 0],
            "y": poles_raw[:, 1],
            "z_base": z_base,
            "radius": radius,
            "height": height,
            "type": [layout.POLE_TYPES[t] for t in types],
        }
    )
    for k, s in enumerate(p.sessions):
        poles[f"in_{s}"] = presence[:, k]
    d_path, _ = p.path_tree.query(poles_raw[:, :2])
    meshed = d_path < cfg.corridor_m + layout.MESH_MARGIN_M
    poles["attachment"] = ""
    frame = _PoleFrame.of(p, poles)
    # Rule order matters twice: the rules draw from rng in turn, and labels accumulate.
    _utility_attachments(cfg, frame)
    _lamp_attachments(rng, frame)
    _sign_attachments(rng, frame)
    _head_height_boxes(cfg, rng, frame)
    poles["attachment"] = frame.attach
    _mesh_poles(p, frame, meshed, presence)
    p.pole_tree = cKDTree(poles_raw[:, :2])
    return poles


@dataclass
class _PoleFrame:
    """Per-pole arrays the attachment rules read, and the boxes and labels they add."""

    xy: np.ndarray
    zb: np.ndarray  # ground under the pole
    r: np.ndarray
    h: np.ndarray
    top: np.ndarray
    ptype: np.ndarray
    ids: np.ndarray
    face_yaw: np.ndarray  # towards the nearest path point: attachments face the path
    fwd: np.ndarray  # unit vector of face_yaw
    u: np.ndarray  # (n, 4) uniforms, one column per attachment rule's coin
    attach: np.ndarray  # label per pole, "" or "a+b+..."
    boxes: dict[str, list]  # per batch of attachment boxes: center, size, yaw, id, mat, pole, cls

    @classmethod
    def of(cls, p: Placement, poles: pd.DataFrame) -> _PoleFrame:
        """The frame of the `poles` table, drawing the rules' coins from `p.rng`."""
        xy = poles[["x", "y"]].to_numpy()
        zb = poles["z_base"].to_numpy()
        h = poles["height"].to_numpy()
        _, nearest = p.path_tree.query(xy)
        to_path = p.corridor[nearest] - xy
        face_yaw = np.arctan2(to_path[:, 1], to_path[:, 0])
        n = len(poles)
        return cls(
            xy,
            zb,
            poles["radius"].to_numpy(),
            h,
            zb + h,
            poles["type"].to_numpy(),
            poles["pole_id"].to_numpy(),
            face_yaw,
            np.column_stack([np.cos(face_yaw), np.sin(face_yaw)]),
            p.rng.random((n, 4)),
            np.array([""] * n, dtype=object),
            {"center": [], "size": [], "yaw": [], "id": [], "mat": [], "pole": [], "cls": []},
        )

    def box(self, mask, center, size, yaw, material, cls="pole_attachment") -> None:
        """One box on each masked pole; `center`, `yaw` (and `size` unless one for all) per pole."""
        n = len(self.xy)
        k = np.flatnonzero(mask)
        b = self.boxes
        b["center"].append(center[k]), b["size"].append(np.broadcast_to(size, (n, 3))[k])
        b["yaw"].append(yaw[k]), b["id"].append(self.ids[k]), b["pole"].append(k)
        b["mat"].append(np.full(len(k), MATERIAL_ID[material])), b["cls"].append(np.full(len(k), CLASS_ID[cls]))

    def label(self, mask, name: str) -> None:
        """Add `name` to the masked poles' attachment labels."""
        self.attach[mask] = np.where(self.attach[mask] == "", name, self.attach[mask] + "+" + name)


def _utility_attachments(cfg: TwinConfig, f: _PoleFrame) -> None:
    """Utility poles: a cross-arm near the top (most), a transformer (some)."""
    utility = f.ptype == "utility"
    m = utility & (f.u[:, 0] < layout.CROSSARM_PROB)
    f.box(m, np.column_stack([f.xy, f.top - layout.CROSSARM_DROP_M]), layout.CROSSARM_SIZE_M, f.face_yaw, "wood")
    f.label(m, "crossarm")
    m = utility & (f.u[:, 1] < cfg.pole_attachment_prob)
    center = np.column_stack(
        [f.xy + (f.r + layout.TRANSFORMER_GAP_M)[:, None] * f.fwd, f.zb + layout.TRANSFORMER_HEIGHT_FRACTION * f.h]
    )
    f.box(m, center, layout.TRANSFORMER_SIZE_M, f.face_yaw, "painted_metal")
    f.label(m, "transformer")


def _lamp_attachments(rng: np.random.Generator, f: _PoleFrame) -> None:
    """Lamp poles: an arm with a head over the path (most), else a post-top lantern."""
    n = len(f.xy)
    lamp = f.ptype == "lamp"
    m = lamp & (f.u[:, 0] < layout.LAMP_ARM_PROB)
    arm = rng.uniform(*layout.LAMP_ARM_LENGTH_M, n)
    section = np.full(n, layout.LAMP_ARM_SECTION_M)
    f.box(
        m,
        np.column_stack([f.xy + (arm / 2)[:, None] * f.fwd, f.top - layout.LAMP_ARM_DROP_M]),
        np.column_stack([arm, section, section]),
        f.face_yaw,
        "painted_metal",
    )
    f.box(
        m,
        np.column_stack([f.xy + arm[:, None] * f.fwd, f.top - layout.LAMP_HEAD_DROP_M]),
        layout.LAMP_HEAD_SIZE_M,
        f.face_yaw,
        "painted_metal",
    )
    f.label(m, "arm+head")
    m = lamp & ~m
    f.box(
        m,
        np.column_stack([f.xy, f.top + layout.LANTERN_SIZE_M[2] / 2]),
        layout.LANTERN_SIZE_M,
        f.face_yaw,
        "painted_metal",
    )
    f.label(m, "lantern")


def _sign_attachments(rng: np.random.Generator, f: _PoleFrame) -> None:
    """Sign poles: a plate near the top (always), sometimes a second one below it."""
    n = len(f.xy)
    m = f.ptype == "sign"
    plate_w = rng.uniform(*layout.SIGN_PLATE_SIDE_M, n)
    plate_h = rng.uniform(*layout.SIGN_PLATE_SIDE_M, n)
    side_yaw = f.face_yaw + np.pi / 2  # plate faces the path: its long axis is across the view line
    front = f.xy + (f.r + layout.SIGN_PLATE_GAP_M)[:, None] * f.fwd
    plate = np.column_stack([plate_w, np.full(n, layout.SIGN_PLATE_THICKNESS_M), plate_h])
    f.box(m, np.column_stack([front, f.top - plate_h / 2]), plate, side_yaw, "retroreflective")
    f.label(m, "sign")
    m = m & (f.u[:, 2] < layout.SECOND_SIGN_PROB)
    f.box(
        m,
        np.column_stack([front, f.top - plate_h - layout.SECOND_SIGN_DROP_M]),
        layout.SECOND_SIGN_SIZE_M,
        side_yaw,
        "retroreflective",
    )
    f.label(m, "sign")


def _head_height_boxes(cfg: TwinConfig, rng: np.random.Generator, f: _PoleFrame) -> None:
    """Lamp, column and utility poles: a few carry a sign or an electrical box at head height."""
    m = (f.ptype != "sign") & (f.u[:, 3] < cfg.pole_attachment_prob * layout.POLE_BOX_PROB_SCALE)
    center = np.column_stack(
        [f.xy + (f.r + layout.POLE_BOX_GAP_M)[:, None] * f.fwd, f.zb + rng.uniform(*layout.POLE_BOX_Z_M, len(f.xy))]
    )
    f.box(m, center, layout.POLE_BOX_SIZE_M, f.face_yaw, "painted_metal")
    f.label(m, "box")


def _mesh_poles(p: Placement, f: _PoleFrame, meshed: np.ndarray, presence: np.ndarray) -> None:
    """Shafts and attachment boxes of the meshed poles, in each session where they stand."""
    shaft_material = np.array([MATERIAL_ID[layout.POLE_DIMENSIONS[t][2]] for t in f.ptype])
    cat = {k: np.concatenate(v) if v and len(v[0].shape) else np.zeros(0) for k, v in f.boxes.items()}
    for k, s in enumerate(p.sessions):
        here = meshed & presence[:, k]
        p.mesh(
            s,
            "cylinders",
            f.ids[here],
            CLASS_ID["pole"],
            shaft_material[here],
            base=np.column_stack([f.xy[here], f.zb[here] - layout.POLE_FOOTING_M]),
            radius=f.r[here],
            height=f.h[here] + layout.POLE_FOOTING_M,
        )
        sel = here[cat["pole"].astype(int)]
        p.mesh(
            s,
            "boxes",
            cat["id"][sel],
            cat["cls"][sel],
            cat["mat"][sel],
            center=cat["center"][sel],
            size=cat["size"][sel],
            yaw=cat["yaw"][sel],
        )
