"""NumPy reference of the batched gymnasium grid world (kernels/env.py): the step on the map's
next_state table, the reward, termination, truncation, NEXT_STEP / SAME_STEP autoreset and the
per-world start/goal draws (replayed with the NumPy port of Warp's RNG), options included."""

import numpy as np

from reference.rng import Stream, rand_init


class GridEnvReference:
    def __init__(self, next_state, nworld, start, goal, max_steps, same_step, seed, goal_reward=10.0,
                 step_reward=0.0, policy=None, beta=None, gamma=1.0, max_option_steps=None):
        self.ns = np.asarray(next_state)
        self.nstate = self.ns.shape[0]
        self.n = nworld
        self.fixed = (start, goal)
        self.max_steps, self.same_step = max_steps, same_step
        self.goal_reward, self.step_reward = goal_reward, step_reward
        self.policy, self.beta = policy, beta
        self.gamma = gamma
        self.max_option_steps = max_option_steps or self.nstate
        self.rng = rand_init(seed & 0x7FFFFFFF, np.arange(nworld)).astype(np.uint64)
        self.state = np.zeros(nworld, np.int64)
        self.goal = np.zeros(nworld, np.int64)
        self.elapsed = np.zeros(nworld, np.int64)
        self.done = np.zeros(nworld, bool)
        self.begin(np.ones(nworld, bool))

    def begin(self, mask):
        """New episodes in the masked worlds: start and goal fixed or drawn (start != goal)."""
        idx = np.flatnonzero(mask)
        for i in idx:
            r = Stream(self.rng[i:i + 1])
            s, g = self.fixed
            if s < 0 and g < 0:
                s = int(r.randi(0, self.nstate)[0])
                g = (s + int(r.randi(1, self.nstate)[0])) % self.nstate
            elif s < 0:
                s = (g + int(r.randi(1, self.nstate)[0])) % self.nstate
            elif g < 0:
                g = (s + int(r.randi(1, self.nstate)[0])) % self.nstate
            self.rng[i] = r.state[0]
            self.state[i], self.goal[i] = s, g
        self.elapsed[idx] = 0
        self.done[idx] = False

    def step(self, choices):
        """-> (state, reward, terminated, truncated, final_state (-1 none), final_goal, option_steps)."""
        n = self.n
        reward = np.zeros(n)
        term = np.zeros(n, bool)
        trunc = np.zeros(n, bool)
        final_state = np.full(n, -1)
        final_goal = np.full(n, -1)
        steps = np.zeros(n, np.int64)
        resetting = self.done.copy()
        for i in range(n):
            if resetting[i]:
                continue
            c, s, ret, disc = int(choices[i]), int(self.state[i]), 0.0, 1.0
            while True:
                a = c if c < 5 else int(self.policy[c - 5, s])
                s = int(self.ns[s, a])
                self.elapsed[i] += 1
                steps[i] += 1
                term[i] = s == self.goal[i]
                trunc[i] = self.max_steps > 0 and self.elapsed[i] >= self.max_steps
                ret += disc * (self.goal_reward if term[i] else self.step_reward)
                disc *= self.gamma
                if c < 5 or term[i] or trunc[i] or self.beta[c - 5, s] == 1 or steps[i] >= self.max_option_steps:
                    break
            reward[i] = ret
            self.state[i] = s
            if term[i] or trunc[i]:
                if self.same_step:
                    final_state[i], final_goal[i] = s, self.goal[i]
                else:
                    self.done[i] = True
        if self.same_step:
            self.begin(term | trunc)
        self.begin(resetting)
        return self.state.copy(), reward, term, trunc, final_state, final_goal, steps
