"""Textbook epsilon-greedy tabular Q-learning (Watkins), replaying Warp's RNG draws in the order
the SMDP kernel makes them, as the reference for the SMDP learner with no options."""

import numpy as np

from .rng import Stream
from .tabular import linear


class QLearning:
    def __init__(self, next_state, start, goal, rng_state, nstate, gamma, lr, eps_start, eps_end, eps_steps,
                 goal_reward, horizon):
        L = len(start)
        self.ns = next_state
        self.start, self.goal = np.asarray(start), np.asarray(goal)
        self.q = np.zeros((L, nstate, 5), np.float32)
        self.s = self.start.copy()
        self.ep = np.zeros(L, int)
        self.rng = [Stream(np.array([r])) for r in rng_state]
        self.t = 0
        self.args = (np.float32(gamma), np.float32(lr), eps_start, eps_end, eps_steps, np.float32(goal_reward), horizon)

    def step(self):
        gamma, lr, e0, e1, en, R, horizon = self.args
        eps = linear(self.t, e0, e1, en)
        for l in range(len(self.s)):
            st, s = self.rng[l], int(self.s[l])
            if st.randf()[0] < eps:
                a = int(st.randf()[0] * np.float32(5.0))  # uniform over the 5 actions
            else:
                a = int(np.argmax(self.q[l, s]))
            s2 = int(self.ns[s, a])
            done = s2 == self.goal[l]
            r = R if done else np.float32(0)
            target = r + (np.float32(0) if done else gamma * self.q[l, s2].max())
            self.q[l, s, a] += lr * (target - self.q[l, s, a])
            self.ep[l] += 1
            if done or self.ep[l] >= horizon:
                self.s[l], self.ep[l] = self.start[l], 0
            else:
                self.s[l] = s2
        self.t += 1
