"""The BP network in NumPy: sigmoid hidden layers, linear output, masked MSE (paper Eq. 4–6, 10).

Works in the *standardised* space: inputs are ``(x − input_mean) / input_std`` and the targets
``(y − output_mean) / output_std``; :mod:`skelfuse.training.trainer` does the standardisation and
writes the model file the Rust core loads (which folds it back into the first and last layers).
The loss is the paper's Eq. 10: the squared *point* error (x, y and z together) averaged over the
points that have a target, i.e. the mean over coordinates × 3 (``POINT_DIM``); Adam does not care
about that scale, plain SGD (whose step is ``lr`` × gradient) does. Weights are stored as the model file stores them: ``weights[i]`` float32[out_i, in_i],
``biases[i]`` float32[out_i], layer 0 on the input side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Glorot factor for the logistic activation (2, as scikit-learn's MLP uses; 6 for tanh/relu).
SIGMOID_INIT_FACTOR = 2.0
#: Outputs per point: the loss averages squared errors over points, not coordinates (Eq. 10).
POINT_DIM = 3


def sigmoid(x: np.ndarray) -> np.ndarray:
    """``1 / (1 + e^-x)`` without overflow warnings (float32 in, float32 out)."""
    return (0.5 * (1.0 + np.tanh(0.5 * x))).astype(x.dtype, copy=False)


@dataclass
class Network:
    """A multilayer perceptron: ``weights[i]`` float32[out, in], ``biases[i]`` float32[out]."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]

    @classmethod
    def initialised(cls, sizes: list[int], rng: np.random.Generator) -> "Network":
        """Glorot-uniform weights and biases for layer sizes ``[n, h1, …, m]``."""
        weights, biases = [], []
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = np.sqrt(SIGMOID_INIT_FACTOR / (fan_in + fan_out))
            weights.append(rng.uniform(-bound, bound, (fan_out, fan_in)).astype(np.float32))
            biases.append(rng.uniform(-bound, bound, fan_out).astype(np.float32))
        return cls(weights, biases)

    @property
    def sizes(self) -> list[int]:
        """``[n, h1, …, m]``."""
        return [self.weights[0].shape[1]] + [w.shape[0] for w in self.weights]

    def copy(self) -> "Network":
        return Network([w.copy() for w in self.weights], [b.copy() for b in self.biases])

    def forward(self, x: np.ndarray) -> np.ndarray:
        """float32[B, n] standardised inputs → float32[B, m] standardised outputs."""
        return self.activations(x)[-1]

    def activations(self, x: np.ndarray) -> list[np.ndarray]:
        """Every layer's output, input first: ``[x, a1, …, output]``."""
        outs = [x]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            z = outs[-1] @ w.T + b
            outs.append(z if i == last else sigmoid(z))
        return outs

    def loss_and_gradients(
        self, x: np.ndarray, y: np.ndarray, mask: np.ndarray | None
    ) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
        """Masked MSE (Eq. 10: mean over the counted points) and its gradients by back-propagation.

        ``x`` float32[B, n], ``y`` float32[B, m] (any value where masked), ``mask`` float32[B, m] of
        0/1 or None (every output counts).
        """
        acts = self.activations(x)
        diff = acts[-1] - y
        if mask is not None:
            diff = diff * mask
            count = max(float(mask.sum()) / POINT_DIM, 1.0 / POINT_DIM)
        else:
            count = float(diff.size) / POINT_DIM
        loss = float(np.einsum("ij,ij->", diff, diff)) / count
        delta = (2.0 / count) * diff
        grad_w: list[np.ndarray] = [np.empty(0)] * len(self.weights)
        grad_b: list[np.ndarray] = [np.empty(0)] * len(self.weights)
        for i in range(len(self.weights) - 1, -1, -1):
            grad_w[i] = delta.T @ acts[i]
            grad_b[i] = delta.sum(axis=0)
            if i > 0:
                a = acts[i]
                delta = (delta @ self.weights[i]) * a * (1.0 - a)
        return loss, grad_w, grad_b

    def loss(self, x: np.ndarray, y: np.ndarray, mask: np.ndarray | None, batch: int = 8192) -> float:
        """Masked MSE over a whole set, in chunks of ``batch`` rows (no gradients)."""
        total, count = 0.0, 0.0
        for start in range(0, len(x), batch):
            diff = self.forward(x[start : start + batch]) - y[start : start + batch]
            if mask is not None:
                m = mask[start : start + batch]
                diff = diff * m
                count += float(m.sum()) / POINT_DIM
            else:
                count += float(diff.size) / POINT_DIM
            total += float(np.einsum("ij,ij->", diff, diff))
        return total / max(count, 1.0 / POINT_DIM)


class Sgd:
    """Plain stochastic gradient descent (the paper's), with optional momentum."""

    def __init__(self, lr: float, momentum: float = 0.0):
        self.lr, self.momentum = lr, momentum
        self.velocity: list[np.ndarray] | None = None

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        if self.momentum == 0.0:
            for p, g in zip(params, grads):
                p -= self.lr * g
            return
        if self.velocity is None:
            self.velocity = [np.zeros_like(p) for p in params]
        for p, g, v in zip(params, grads, self.velocity):
            v *= self.momentum
            v -= self.lr * g
            p += v


class Adam:
    """Adam (Kingma & Ba 2015) with the usual β1 = 0.9, β2 = 0.999, ε = 1e-8."""

    def __init__(self, lr: float, beta1: float = 0.9, beta2: float = 0.999, eps: float = 1e-8):
        self.lr, self.beta1, self.beta2, self.eps = lr, beta1, beta2, eps
        self.t = 0
        self.m: list[np.ndarray] | None = None
        self.v: list[np.ndarray] | None = None

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        if self.m is None or self.v is None:
            self.m = [np.zeros_like(p) for p in params]
            self.v = [np.zeros_like(p) for p in params]
        self.t += 1
        scale = self.lr * np.sqrt(1 - self.beta2**self.t) / (1 - self.beta1**self.t)
        for p, g, m, v in zip(params, grads, self.m, self.v):
            m *= self.beta1
            m += (1 - self.beta1) * g
            v *= self.beta2
            v += (1 - self.beta2) * (g * g)
            p -= (scale * m / (np.sqrt(v) + self.eps)).astype(p.dtype, copy=False)


def make_optimizer(name: str, lr: float, momentum: float = 0.0) -> Sgd | Adam:
    """``"sgd"`` or ``"adam"``."""
    from ..errors import InputValueError

    if not (np.isfinite(lr) and lr > 0):
        raise InputValueError(f"lr: expected a learning rate > 0, got {lr}")
    if name == "sgd":
        return Sgd(lr, momentum)
    if name == "adam":
        return Adam(lr)
    raise InputValueError(f"optimizer: expected 'sgd' or 'adam', got {name!r}")
