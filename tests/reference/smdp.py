"""References for the SMDP learner, replaying Warp's RNG draws in the order the kernels make them:
textbook epsilon-greedy tabular Q-learning (Watkins) for the learner with no options, and
``SMDP``, the learner with options, tie rules and option-choice rules written from their
definitions (sets of tied and choosable choices) rather than from the kernels' loops."""

import numpy as np

from .rng import Stream, rand_init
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


# ---------------------------------------------------------------- the SMDP learner with options

NUM_ACTIONS = 5
EVAL_STREAM = 0x6576616C  # kernels/smdp.py: the evaluation stream is rand_init(rng state, EVAL_STREAM)
F = np.float32


def linear32(t, start, end, n):
    """linear_schedule in float32, operation by operation."""
    frac = min(F(t) / F(max(n, 1)), F(1.0))
    return F(start) + (F(end) - F(start)) * frac


def may_choose(next_state, policy, beta, o, s, option_choice):
    """Option o may be chosen at s: initiation (beta(s) = 0), no-immediate (also its first step
    moves to s' != s with beta(s') = 0)."""
    if beta[o, s] != 0:
        return False
    if option_choice == "no-immediate":
        s1 = int(next_state[s, policy[o, s]])
        return s1 != s and beta[o, s1] == 0
    return True


def choosable(next_state, policy, beta, nopt, s, option_choice):
    return list(range(NUM_ACTIONS)) + [NUM_ACTIONS + o for o in range(nopt)
                                       if may_choose(next_state, policy, beta, o, s, option_choice)]


def tie_break(qs, choices, rule, stream):
    """The greedy choice among ``choices`` by the tie rule (stream: a reference Stream, drawn
    once, randi(0, n), when n > 1 choices tie under the random rule)."""
    best = max(qs[c] for c in choices)
    tied = [c for c in choices if qs[c] == best]  # in index order
    if rule == "lowest" or len(tied) == 1:
        return tied[0]
    if rule == "lowest-move":
        return tied[1] if tied[0] == 0 else tied[0]
    assert rule == "random"
    return tied[int(stream.randi(0, len(tied))[0])]


def tie_count(qs, choices):
    best = max(qs[c] for c in choices)
    return sum(qs[c] == best for c in choices)


def explore(u, weight, choices, nchoice):
    """Weight e per action and 1 per choosable option; the first choice whose cumulative weight
    exceeds u * total (float32, in the kernel's order)."""
    total = F(NUM_ACTIONS) * weight
    for c in choices[NUM_ACTIONS:]:
        total = total + F(1.0)
    target = u * total
    acc = F(0.0)
    for c in range(nchoice):
        w = weight if c < NUM_ACTIONS else (F(1.0) if c in choices else F(0.0))
        acc = acc + w
        if w > 0 and acc > target:
            return c
    return NUM_ACTIONS - 1


class SMDP:
    """SMDP Q-learning over actions + options with intra-option updates, one learner at a time,
    replaying the kernel's RNG draws: per decision randf (epsilon test), then randf (explore) or
    the tie rule's draw. Fields mirror warp_sro.tabular.smdp.SMDPLearners.arrays."""

    def __init__(self, next_state, start, goal, optset, nopt, scheme, ratio, policy, beta, size_ratio, rng_state,
                 cfg, total_steps):
        self.ns = np.asarray(next_state)
        self.start, self.goal = np.asarray(start), np.asarray(goal)
        self.optset, self.nopt = np.asarray(optset), np.asarray(nopt)
        self.scheme, self.ratio = np.asarray(scheme), np.asarray(ratio, F)
        self.policy, self.beta, self.size_ratio = np.asarray(policy), np.asarray(beta), np.asarray(size_ratio, F)
        L, nstate = len(start), self.ns.shape[0]
        self.K = self.policy.shape[1]
        self.cfg = cfg
        self.eps_steps = cfg.eps_steps or total_steps
        self.max_option_steps = cfg.max_option_steps or nstate
        self.q = np.zeros((L, nstate, NUM_ACTIONS + self.K), F)
        self.state = self.start.copy()
        self.option = np.full(L, -1)
        self.opt_start = np.zeros(L, int)
        self.opt_return = np.zeros(L, F)
        self.opt_discount = np.ones(L, F)
        self.opt_steps = np.zeros(L, int)
        self.episode_steps = np.zeros(L, int)
        self.last_option = np.full(L, -1)
        self.rng = np.asarray(rng_state, np.uint64).copy()
        self.visits = np.zeros((L, nstate), int)
        self.decisions = np.zeros(L, int)
        self.option_picks = np.zeros(L, int)
        self.t = 0
        self.ties = 0  # greedy decisions of training with more than one maximal choice

    def _choices(self, l, s):
        k = self.optset[l]
        return choosable(self.ns, self.policy[k], self.beta[k], self.nopt[l], s, self.cfg.option_choice)

    def step(self):
        c = self.cfg
        gamma, lr, R = F(c.gamma), F(c.lr), F(c.goal_reward)
        eps = linear32(self.t, c.eps_start, c.eps_end, self.eps_steps)
        for l in range(len(self.state)):
            st = Stream(self.rng[l:l + 1])
            k_set, s, o = self.optset[l], int(self.state[l]), int(self.option[l])
            pol, beta, q = self.policy[k_set], self.beta[k_set], self.q[l]
            first = False
            a = 0
            if o < 0:
                choices = self._choices(l, s)
                if st.randf()[0] < eps:
                    weight = F(1.0)
                    if self.scheme[l] in (1, 2):  # NU, AE
                        weight = self.ratio[l]
                    if self.scheme[l] == 2 and self.last_option[l] >= 0:
                        weight = self.ratio[l] * self.size_ratio[k_set, self.last_option[l]]
                    ch = explore(st.randf()[0], weight, choices, NUM_ACTIONS + self.K)
                else:
                    self.ties += tie_count(q[s], choices) > 1
                    ch = tie_break(q[s], choices, c.tie_rule_train, st)
                self.decisions[l] += 1
                if ch >= NUM_ACTIONS:
                    o, first = ch - NUM_ACTIONS, True
                    self.option_picks[l] += 1
                    self.opt_start[l], self.opt_return[l], self.opt_discount[l], self.opt_steps[l] = s, 0, 1, 0
                    self.last_option[l] = o
                else:
                    a = ch
            if o >= 0:
                a = int(pol[o, s])
            s2 = int(self.ns[s, a])
            done = s2 == self.goal[l]
            r = R if done else F(0.0)
            self.visits[l, s2] += 1
            v = F(0.0) if done else max(q[s2, ch] for ch in self._choices(l, s2))
            q[s, a] = q[s, a] + lr * (r + gamma * v - q[s, a])
            # intra-option: options executing at s (beta = 0) that take a there
            for k in range(self.nopt[l]):
                if beta[k, s] == 0 and pol[k, s] == a and not (first and k == o):
                    u = q[s2, NUM_ACTIONS + k] if (not done and beta[k, s2] == 0) else v
                    q[s, NUM_ACTIONS + k] = q[s, NUM_ACTIONS + k] + lr * (r + gamma * u - q[s, NUM_ACTIONS + k])
            ep = self.episode_steps[l] + 1
            cut = ep >= c.train_horizon
            if o >= 0:
                self.opt_return[l] = self.opt_return[l] + self.opt_discount[l] * r
                self.opt_discount[l] = self.opt_discount[l] * gamma
                self.opt_steps[l] += 1
                if done or cut or beta[o, s2] == 1 or self.opt_steps[l] >= self.max_option_steps:
                    s0 = self.opt_start[l]
                    q[s0, NUM_ACTIONS + o] = q[s0, NUM_ACTIONS + o] + lr * (
                        self.opt_return[l] + self.opt_discount[l] * v - q[s0, NUM_ACTIONS + o])
                    o = -1
            s = s2
            if done or cut:
                s, ep, o = int(self.start[l]), 0, -1
            self.state[l], self.option[l], self.episode_steps[l] = s, o, ep
            self.rng[l] = st.state[0]
        self.t += 1

    def evaluate(self, horizon):
        """Greedy episodes from the starts, at most ``horizon`` primitive steps (options cut at the
        cap); returns (return, steps) per learner. The random tie rule draws from
        rand_init(rng state, EVAL_STREAM); nothing of the learner changes."""
        c = self.cfg
        gamma, R = F(c.gamma), F(c.goal_reward)
        ret, steps = np.zeros(len(self.state), F), np.full(len(self.state), horizon)
        for l in range(len(self.state)):
            st = Stream(np.array([rand_init(int(self.rng[l]), EVAL_STREAM)]))
            k_set, s, o, tau, disc = self.optset[l], int(self.start[l]), -1, 0, F(1.0)
            for t in range(horizon):
                if o < 0:
                    ch = tie_break(self.q[l, s], self._choices(l, s), c.tie_rule_eval, st)
                    o, tau, a = (ch - NUM_ACTIONS, 0, 0) if ch >= NUM_ACTIONS else (-1, tau, ch)
                if o >= 0:
                    a = int(self.policy[k_set, o, s])
                s = int(self.ns[s, a])
                tau += 1
                if s == self.goal[l]:
                    ret[l], steps[l] = R * disc, t + 1
                    break
                disc = disc * gamma
                if o >= 0 and (self.beta[k_set, o, s] == 1 or tau >= self.max_option_steps):
                    o = -1
        return ret, steps
