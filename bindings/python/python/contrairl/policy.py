"""Trained policies (``*.policy.safetensors``: SAC or ARS) as batched NumPy functions."""

from __future__ import annotations

import os

import numpy as np

from . import _native


class Policy:
    """A policy file written by ``contrairl-gpu expert`` (the experts beside the demos).

    ``act(obs)`` gives the deterministic action (SAC: tanh of the mean; ARS: its linear map);
    ``sample(obs, rng)`` draws from SAC's squashed Gaussian. Observations are raw, actions
    are in the actuators' control range; a 1-D observation gives a 1-D action.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self._native = _native.Policy(self.path)

    @property
    def env(self) -> str:
        return self._native.env

    @property
    def kind(self) -> str:
        return self._native.kind

    @property
    def context(self):
        return self._native.context

    @property
    def obs_dim(self) -> int:
        return self._native.obs_dim

    @property
    def action_dim(self) -> int:
        return self._native.action_dim

    def act(self, obs):
        obs = np.asarray(obs, dtype=np.float64)
        a = self._native.act(np.ascontiguousarray(np.atleast_2d(obs)))
        return a[0] if obs.ndim == 1 else a

    def sample(self, obs, rng: np.random.Generator | None = None):
        obs = np.asarray(obs, dtype=np.float64)
        rows = np.atleast_2d(obs)
        rng = np.random.default_rng() if rng is None else rng
        eps = rng.standard_normal((rows.shape[0], self.action_dim)).astype(np.float32)
        a = self._native.sample(np.ascontiguousarray(rows), eps)
        return a[0] if obs.ndim == 1 else a

    __call__ = act

    def to_onnx(self, path):
        """Writes the deterministic policy as an ONNX model (see ``contrairl.onnx_export``):
        input ``obs`` ``(n, obs_dim)`` float64, output ``action`` ``(n, action_dim)`` float32."""
        from .onnx_export import export_policy

        return export_policy(self, path)

    def parameters(self) -> dict:
        """The arrays the policy computes with (``kind``; SAC: ``layers``, ``obs_mean``,
        ``obs_var``, ``obs_clip``, ``normalize_obs``, ``ctrl_low``, ``ctrl_high``; linear:
        ``weights``, ``obs_mean``, ``obs_std``)."""
        return self._native.parameters()

    def __repr__(self) -> str:
        trained = f", trained in {self.context}" if self.context else ""
        return f"Policy({self.path!r}: {self.kind} on {self.env}{trained})"
