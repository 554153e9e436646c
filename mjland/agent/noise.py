"""Ornstein-Uhlenbeck exploration noise (Lillicrap et al. 2015; the paper's equation 2).

    x_{k+1} = x_k + theta (mu - x_k) dt + sigma sqrt(dt) N(0, 1)

per action dimension, in normalised action units (the actor's tanh range [-1, 1]); the agent
scales it by each command's half range (0.35 rad for a surface, 0.5 for the throttle). The
stationary standard deviation is sigma / sqrt(2 theta - theta^2 dt) (discrete process) and the
correlation time 1 / theta in units of dt: with theta 0.15, sigma 0.2, dt 1 that is 0.38 and
about 6.7 agent steps. dt is explicit because libraries differ (SB3's default is 0.01, which
correlates the noise over ~670 steps).
"""

import numpy as np


class OrnsteinUhlenbeck:
    def __init__(self, size: int, rng: np.random.Generator, theta=0.15, sigma=0.2, dt=1.0, mu=0.0):
        """Args:
          size: number of action dimensions.
          rng: the only source of randomness (seeded by the caller).
          theta, sigma, dt, mu: process parameters (dt in agent steps).
        """
        self.size, self.rng = size, rng
        self.theta, self.sigma, self.dt, self.mu = theta, sigma, dt, mu
        self.reset()

    def reset(self):
        """Starts a new episode at the mean."""
        self.state = np.full(self.size, self.mu, dtype=np.float64)

    def __call__(self) -> np.ndarray:
        self.state = (self.state + self.theta * (self.mu - self.state) * self.dt
                      + self.sigma * np.sqrt(self.dt) * self.rng.standard_normal(self.size))
        return self.state.copy()

    @property
    def stationary_std(self) -> float:
        return self.sigma / np.sqrt(2 * self.theta - self.theta ** 2 * self.dt)
