"""Draw the planar Hydroid in a double-support posture: docs/img/hydroid.png.

Run from anywhere: ``python docs/make_model_figure.py [output.png]``. The
drawing uses the package's model (Biped + Pinocchio forward kinematics), so it
shows the frames and conventions the code really has.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from bipedopt import Biped, HydroidParameters  # noqa: E402

COLOURS = {"left": "tab:blue", "right": "tab:red"}


def leg_ik(hip, ankle, thigh, shin):
    """Paper angles (thigh, shin) from the downward vertical, CCW, knee bent forward."""
    d = ankle - hip
    dist = np.hypot(*d)
    phi = np.arctan2(d[0], -d[1])  # direction of hip->ankle, CCW from straight down
    alpha = np.arccos((thigh**2 + dist**2 - shin**2) / (2 * thigh * dist))
    beta = np.arccos((shin**2 + dist**2 - thigh**2) / (2 * shin * dist))
    return phi + alpha, phi - beta  # knee flexion = alpha + beta >= 0


def walking_posture(b: Biped) -> np.ndarray:
    """Paper coordinates: left foot flat in front, right foot behind on its toe."""
    l1, l2, f = b.shin_length, b.thigh_length, b.foot
    q5, q2, q1, qf1 = 0.05, 0.30, 0.15, 0.0  # trunk, left thigh, left shin, left foot [rad]
    # Hip height that puts the left sole on the ground (A9 with y_sole = 0).
    y = l2 * np.cos(q2) + l1 * np.cos(q1) + f.height * np.cos(qf1)
    hip = np.array([0.0, y])
    qf2 = -0.35  # rear foot rotated clockwise about its toe: heel up [rad]
    toe_from_ankle = np.array([f.toe * np.cos(qf2) + f.height * np.sin(qf2),
                               f.toe * np.sin(qf2) - f.height * np.cos(qf2)])  # (A5)
    ankle = np.array([-0.25, -toe_from_ankle[1]])  # rear ankle 0.25 m behind the hip, toe at z = 0
    q3, q4 = leg_ik(hip, ankle, l2, l1)
    return np.array([qf1, qf2, q1, q2, q3, q4, q5, hip[0], hip[1]])


def draw(b: Biped, q_paper: np.ndarray, path: Path) -> None:
    """Stick drawing with frames, joints and axes."""
    model, data = b.model, b.model.createData()
    q = b.from_paper(q_paper)
    pin.framesForwardKinematics(model, data, q)

    def xz(p):
        return np.asarray(p)[[0, 2]]

    fig, ax = plt.subplots(figsize=(7.5, 8.5))
    ax.axhline(0.0, color="0.3", lw=1.5)
    ax.fill_between([-0.75, 0.75], -0.05, 0.0, color="0.88", zorder=0)

    # Trunk: from the hip along the trunk's +z axis.
    trunk = data.oMi[b.base_joint_ids[2]]
    hip = xz(trunk.translation)
    top = xz(trunk.act(np.array([0.0, 0.0, HydroidParameters().trunk_length])))
    ax.plot(*np.c_[hip, top], color="0.35", lw=9, solid_capstyle="round", zorder=2)
    ax.text(*(top + [0.03, -0.08]), "trunk $q_5$", fontsize=10)

    labels = {"left": ("$q_2$", "$q_1$", "$q_{f1}$"), "right": ("$q_3$", "$q_4$", "$q_{f2}$")}
    label_offsets = {  # where each frame's label goes, relative to the frame [m]
        "left_heel": (-0.10, -0.11), "left_sole": (0.00, -0.17), "left_toe": (0.06, -0.11),
        "right_heel": (-0.36, 0.09), "right_sole": (-0.40, -0.02), "right_toe": (-0.22, -0.12),
    }
    for side in ("left", "right"):
        c = COLOURS[side]
        hip_, knee, ankle = (xz(data.oMi[j].translation) for j in b.joint_ids[side])
        frames = {r: xz(data.oMf[i].translation) for r, i in b.frame_ids[side].items()}
        z = 3 if side == "left" else 1
        ax.plot(*np.c_[hip_, knee, ankle], color=c, lw=5, solid_capstyle="round", zorder=z)
        foot = np.c_[ankle, frames["heel"], frames["toe"], ankle]
        ax.fill(*foot, color=c, alpha=0.25, zorder=z)
        ax.plot(*foot, color=c, lw=2.5, zorder=z)
        for p in (knee, ankle):
            ax.plot(*p, "o", ms=8, mfc="white", mec=c, mew=2, zorder=5)
        thigh_l, shin_l, foot_l = labels[side]
        dx, ha = (0.03, "left") if side == "left" else (-0.04, "right")
        for text, p, size in ((f"thigh {thigh_l}", (hip_ + knee) / 2, 10),
                              (f"shin {shin_l}", (knee + ankle) / 2, 10),
                              (f"{side}_knee", knee, 8), (f"{side}_ankle", ankle + [0, 0.02], 8)):
            ax.text(p[0] + dx, p[1], text, color=c, fontsize=size, ha=ha, va="center")
        ax.text(*(frames["sole"] + ([0.11, 0.05] if side == "left" else [0.05, 0.06])),
                f"foot {foot_l}", color=c, fontsize=9)
        for role, p in frames.items():
            name = f"{side}_{role}"
            ax.plot(*p, "s" if role == "sole" else "o", ms=6, color=c, zorder=6)
            t = p + label_offsets[name]
            ax.annotate(name, xy=p, xytext=t, fontsize=9, color=c, family="monospace",
                        arrowprops=dict(arrowstyle="-", color=c, lw=0.7))

    ax.plot(*hip, "o", ms=11, mfc="white", mec="k", mew=2, zorder=7)
    ax.annotate("hip = trunk frame\n(x, y) in the paper\nleft_hip, right_hip", xy=hip,
                xytext=hip + [0.10, 0.06], fontsize=9,
                arrowprops=dict(arrowstyle="-", color="k", lw=0.7))
    com = xz(b.com(q))
    ax.plot(*com, marker="+", ms=14, mew=2, color="k", zorder=8)
    ax.annotate(f"CoM, {com[1] - hip[1]:.3f} m above the hip", xy=com, xytext=com + [-0.55, 0.10],
                fontsize=9, arrowprops=dict(arrowstyle="-", color="k", lw=0.7))

    # World axes at the origin.
    o = np.array([0.45, 1.05])
    for v, name in (([0.15, 0.0], "x"), ([0.0, 0.15], "z")):
        ax.annotate("", xy=o + v, xytext=o, arrowprops=dict(arrowstyle="-|>", lw=1.8, color="k"))
        ax.text(*(o + 1.15 * np.array(v) + [-0.012, -0.012]), name, fontsize=13)
    ax.plot(*o, "o", ms=9, mfc="white", mec="k")
    ax.plot(*o, "x", ms=6, color="k")
    ax.text(*(o + [0.02, -0.045]), "y (into page)", fontsize=8)
    ax.text(*(o + [0.0, 0.22]), "world axes", fontsize=9)

    ax.text(-0.74, 1.42,
            "paper angles: absolute, CCW positive (about $-y$)\n"
            "Pinocchio joints: relative, about $+y$ (clockwise here)\n"
            "left leg (1) blue, right leg (2) red", fontsize=9, va="top")
    ax.set_xlim(-0.75, 0.75)
    ax.set_ylim(-0.25, 1.45)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (forward)")
    ax.set_ylabel("z [m] (up; the paper's y)")
    ax.set_title("Planar Hydroid, double support: left flat, right on its toe")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    print(path)


def main() -> None:
    """Build the Hydroid, pick the posture, draw it."""
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "img" / "hydroid.png"
    b = Biped.hydroid()
    draw(b, walking_posture(b), out)


if __name__ == "__main__":
    main()
