"""The viewer's camera: the scene camera's projection (as `preview.reflect.camera_rays`:
vertical fov, aspect w/h, looking down -back) plus orbit, pan and zoom about a target."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np


def look_at_view(position, target, up):
    back = position - target
    back = back / np.linalg.norm(back)
    right = np.cross(up, back)
    right = right / np.linalg.norm(right)
    up2 = np.cross(back, right)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, up2, back
    view[:3, 3] = -view[:3, :3] @ position
    return view


def perspective(fov_deg, aspect, near, far):
    f = 1.0 / np.tan(np.radians(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


@dataclass
class OrbitCamera:
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float
    extent: float  # scene size: sets the clip planes and the pan/zoom speed

    @classmethod
    def from_scene(cls, scene):
        c = scene.camera
        return cls(np.array(c.position, float), np.array(c.look_at, float),
                   np.array(c.up, float), float(c.fov), max(scene.extent, 1e-30))

    def copy(self):
        return copy.deepcopy(self)

    def view(self):
        return look_at_view(self.position, self.target, self.up)

    def clip(self):
        d = np.linalg.norm(self.position - self.target) + 2.0 * self.extent
        return d * 1e-4, d * 2.0

    def projection(self, aspect):
        return perspective(self.fov, aspect, *self.clip())

    def state(self):
        """What the view depends on, as a comparable tuple (the window's motion test)."""
        return (*self.position, *self.target, *self.up, self.fov)

    def view_projection(self, width, height):
        return self.projection(width / height) @ self.view()

    def project(self, X, width, height):
        """Pixel coordinates (x right, y down, pixel centres at +0.5) and depth of points X."""
        X = np.atleast_2d(np.asarray(X, float))
        clip = np.c_[X, np.ones(len(X))] @ self.view_projection(width, height).T
        ndc = clip[:, :3] / clip[:, 3:4]
        px = (ndc[:, 0] + 1) * 0.5 * width
        py = (1 - ndc[:, 1]) * 0.5 * height
        return np.c_[px, py], clip[:, 3]

    # Interaction ---------------------------------------------------------------------
    def orbit(self, dx_deg, dy_deg):
        offset = self.position - self.target
        r = np.linalg.norm(offset)
        up = self.up / np.linalg.norm(self.up)
        # Rotate about the world up, then about the camera's right axis (clamped at the poles).
        offset = _rotate(offset, up, np.radians(-dx_deg))
        right = np.cross(up, offset)
        right /= max(np.linalg.norm(right), 1e-30)
        turned = _rotate(offset, right, np.radians(-dy_deg))
        if abs(np.dot(turned / r, up)) < 0.995:
            offset = turned
        self.position = self.target + offset

    def pan(self, dx, dy):
        """Move target and eye by fractions (dx, dy) of the view height at the target."""
        view = self.view()
        dist = np.linalg.norm(self.position - self.target)
        h = 2 * dist * np.tan(np.radians(self.fov) / 2)
        move = (-dx * view[0, :3] + dy * view[1, :3]) * h
        self.position = self.position + move
        self.target = self.target + move

    def zoom(self, steps):
        offset = (self.position - self.target) * (0.9 ** steps)
        if np.linalg.norm(offset) > self.extent * 1e-4:
            self.position = self.target + offset


def _rotate(v, axis, angle):
    axis = axis / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1 - c)
