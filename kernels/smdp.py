"""SMDP Q-learning kernels over primitive actions + options, with intra-option value updates
(Sutton, Precup & Singh 1999), batched over independent learners.

A learner l is one (method, seed, start/goal pair). Its choices are the 5 primitive actions
(c < 5) and the options of its option set (c = 5 + o, o < nopt[l]). Option o executes at s where
beta_o(s) = 0 and may be chosen there (its initiation set) by the rule ``option_choice``; greedy
ties follow ``tie_rule_train`` / ``tie_rule_eval`` (``smdp_kernels`` defines them).
"""

import functools
import types

import warp as wp

from .constants import NUM_ACTIONS, SCHEME_AE, SCHEME_NU
from .schedule import linear_schedule

wp.set_module_options({"enable_backward": False})



@wp.struct
class Tasks:
    start: wp.array(dtype=wp.int32)  # (L,) start state of each episode
    goal: wp.array(dtype=wp.int32)  # (L,) goal state (+reward, episode ends)
    optset: wp.array(dtype=wp.int32)  # (L,) option set of the learner (ignored when nopt = 0)
    nopt: wp.array(dtype=wp.int32)  # (L,) number of options
    scheme: wp.array(dtype=wp.int32)  # (L,) exploration scheme: uniform, NU or AE
    ratio: wp.array(dtype=float)  # (L,) e of options : actions = 1 : e (NU, AE)


@wp.struct
class OptionSets:
    packed: wp.array3d(dtype=wp.int32)  # (nset, nstate, option_words(K)[2]): warp_sro.tabular.smdp.pack_options
    size_ratio: wp.array2d(dtype=float)  # (nset, K) cluster size / mean cluster size (AE)


# The option sets as the kernels read them: for each (set, state) a few int32 words that hold every
# option's greedy action pi_k(s) (4 bits each, 8 to a word), its termination beta_k(s) (1 bit) and
# whether it may be chosen at s (1 bit, by the option-choice rule), so that a state's option data
# is one short contiguous read instead of 3 K loads strided by nstate.
POLICY_BITS = 4
POLICIES_PER_WORD = 32 // POLICY_BITS
POLICY_MASK = (1 << POLICY_BITS) - 1


def option_words(K: int) -> tuple[int, int, int]:
    """(words of policies, words of beta bits, words in all) for K options."""
    pw = -(-K * POLICY_BITS // 32)
    bw = -(-K // 32)
    return pw, bw, pw + 2 * bw


@wp.struct
class Learners:
    q: wp.array3d(dtype=float)  # (L, nstate, 5 + K) Q over actions and options
    state: wp.array(dtype=wp.int32)  # (L,) current state
    option: wp.array(dtype=wp.int32)  # (L,) executing option, -1 when none
    opt_start: wp.array(dtype=wp.int32)  # (L,) state where the executing option started
    opt_return: wp.array(dtype=float)  # (L,) discounted reward since then
    opt_discount: wp.array(dtype=float)  # (L,) gamma^tau
    opt_steps: wp.array(dtype=wp.int32)  # (L,) tau, steps of the executing option
    episode_steps: wp.array(dtype=wp.int32)  # (L,) steps in the current episode
    last_option: wp.array(dtype=wp.int32)  # (L,) most recently used option (AE), -1 none
    rng: wp.array(dtype=wp.uint32)  # (L,)
    visits: wp.array2d(dtype=wp.int32)  # (L, nstate) state-visit counts
    decisions: wp.array(dtype=wp.int32)  # (L,) choices made (outside options)
    option_picks: wp.array(dtype=wp.int32)  # (L,) of which options


@wp.struct
class Params:
    gamma: float
    lr: float
    eps_start: float
    eps_end: float
    eps_steps: int  # length of the linear epsilon schedule
    goal_reward: float
    train_horizon: int  # an episode is cut (and restarted) after this many steps
    max_option_steps: int  # an option is cut after this many steps


# Greedy tie rules (the kernels are specialised on them) and option-choice rules (see smdp_kernels).
TIE_RULES = ("lowest", "random", "lowest-move")
OPTION_CHOICES = ("initiation", "no-immediate")

# Offset of the evaluation's own RNG stream: rand_init(rng state of the learner, EVAL_STREAM).
EVAL_STREAM = wp.constant(0x6576616C)


@functools.cache
def smdp_kernels(K: int, tie_rule_train: str = "lowest", tie_rule_eval: str = "lowest"):
    """The SMDP kernels specialised for option sets of K options: the loops over the 5 + K choices
    are unrolled at compile time (on a GPU their loads then overlap instead of queueing).

    The greedy tie rules of training and evaluation (``TIE_RULES``) are compile-time choices too
    (``wp.static``); the defaults are (lowest, lowest). The option-choice rule (``OPTION_CHOICES``) is data: the host's mask of
    where each option may be chosen (``warp_sro.tabular.smdp.choosable``), packed with the sets.

    Tie rules, among the available choices c with Q(s, c) = max_c' Q(s, c'):
      lowest       the lowest choice index (the no-op, action 0, when all Q are 0);
      random       uniform among the tied maxima: one draw ``randi(0, n)`` of the stream when
                   n > 1 choices tie (none otherwise), the n tied in index order;
      lowest-move  the lowest index other than the no-op when another choice ties with it
                   (else as lowest).
    Option choice, where option o may be chosen at s (and counts in max_c Q(s, c)):
      initiation    beta_o(s) = 0;
      no-immediate  beta_o(s) = 0, and its first step s' = next_state[s, pi_o(s)] leaves s
                    (s' != s: not the no-op, nor a move into a wall) to a state where it goes
                    on (beta_o(s') = 0): an option that would run a single step and stop, or
                    stand still, is not offered.
    An option executes (and takes intra-option updates) wherever beta_o(s) = 0 either way."""
    if tie_rule_train not in TIE_RULES or tie_rule_eval not in TIE_RULES:
        raise ValueError(f"tie rules are {', '.join(TIE_RULES)}, got {tie_rule_train!r}, {tie_rule_eval!r}")
    NCHOICE = NUM_ACTIONS + K

    # What the kernels need of one state s, held in registers: Q(s, .) of the learner, its option
    # set's packed words (pi_k(s), beta_k(s), whether option k may be chosen at s) and
    # next_state[s, .]. All of a state's loads are issued together, as soon as the state is known,
    # so that on a GPU a step waits on one round of memory latency instead of a chain of dependent
    # loads (the choice, the step and the updates then read registers only).
    ROW = wp.types.vector(length=NCHOICE, dtype=wp.float32)  # Q(s, c), c < 5 + K
    OPTS = wp.types.vector(length=K, dtype=wp.int32)  # one int per option k < K
    PW, BW, W = option_words(K)
    WORDS = wp.types.vector(length=W, dtype=wp.int32)  # the option sets' packed words of one state
    MOVES = wp.types.vector(length=NUM_ACTIONS, dtype=wp.int32)  # next_state[s, a], a < 5
    CHOICES = wp.types.vector(length=NCHOICE, dtype=wp.int32)  # 1 where choice c may be taken at s

    @wp.func
    def load_row(q: wp.array3d(dtype=float), l: int, s: int):
        row = ROW()
        for c in range(wp.static(NCHOICE)):
            row[c] = q[l, s, c]
        return row


    @wp.func
    def load_words(packed: wp.array3d(dtype=wp.int32), set_id: int, s: int):
        v = WORDS()
        for w in range(wp.static(W)):
            v[w] = packed[set_id, s, w]
        return v


    @wp.func
    def policies(words: WORDS):
        # pi_k(s) of every option k
        v = OPTS()
        for k in range(wp.static(K)):
            v[k] = (words[k // POLICIES_PER_WORD] >> (POLICY_BITS * (k % POLICIES_PER_WORD))) & POLICY_MASK
        return v


    @wp.func
    def terminations(words: WORDS):
        # beta_k(s) of every option k
        v = OPTS()
        for k in range(wp.static(K)):
            v[k] = (words[PW + k // 32] >> (k % 32)) & 1
        return v


    @wp.func
    def load_moves(next_state: wp.array2d(dtype=wp.int32), s: int):
        v = MOVES()
        for a in range(wp.static(NUM_ACTIONS)):
            v[a] = next_state[s, a]
        return v


    @wp.func
    def availability(words: WORDS, nopt: int):
        # 1 where choice c may be taken at s: every action (c < 5); option k = c - 5 where it exists
        # (k < nopt) and may be chosen at s (the host's mask of the option-choice rule: initiation,
        # beta_k(s) = 0; no-immediate, also s' = next_state[s, pi_k(s)] != s and beta_k(s') = 0).
        v = CHOICES()
        for c in range(wp.static(NUM_ACTIONS)):
            v[c] = 1
        for k in range(wp.static(K)):
            v[NUM_ACTIONS + k] = wp.where(k < nopt, (words[PW + BW + k // 32] >> (k % 32)) & 1, 0)
        return v


    @wp.func
    def load_state(q: wp.array3d(dtype=float), l: int, sets: OptionSets, set_id: int,
                   next_state: wp.array2d(dtype=wp.int32), s: int, nopt: int):
        # Everything of state s at once: (Q(s, .), beta_k(s), pi_k(s), availability, next_state[s, .]).
        words = load_words(sets.packed, set_id, s)
        return (load_row(q, l, s), terminations(words), policies(words), availability(words, nopt),
                load_moves(next_state, s))


    @wp.func
    def pick_opt(v: OPTS, o: int):
        # v[o] by selects over the unrolled options (a dynamic index would put v in local memory)
        x = int(0)
        for k in range(wp.static(K)):
            if k == o:
                x = v[k]
        return x


    @wp.func
    def pick_move(v: MOVES, a: int):
        x = int(0)
        for c in range(wp.static(NUM_ACTIONS)):
            if c == a:
                x = v[c]
        return x


    @wp.func
    def pick_value(row: ROW, c: int):
        x = float(0.0)
        for i in range(wp.static(NCHOICE)):
            if i == c:
                x = row[i]
        return x


    @wp.func
    def max_value(row: ROW, avail: CHOICES):
        # max_c Q(s, c) over actions and available options; row = Q(s, .), avail at s.
        best = row[0]
        for c in range(1, wp.static(NCHOICE)):
            if avail[c] == 1:
                v = row[c]
                if v > best:
                    best = v
        return best


    def greedy_rule(rule: str):
        RANDOM = rule == "random"
        LOWEST_MOVE = rule == "lowest-move"

        @wp.func
        def greedy_choice(row: ROW, avail: CHOICES, r: wp.uint32):
            # argmax_c Q(s, c) over actions and available options (row = Q(s, .), avail at s), ties
            # by the rule; returns (choice, max, RNG state after the draws of the rule).
            best_c = int(0)
            best = row[0]
            ntie = int(1)
            for c in range(1, wp.static(NCHOICE)):
                if avail[c] == 1:
                    v = row[c]
                    if v > best:
                        best = v
                        best_c = c
                        if wp.static(RANDOM):
                            ntie = 1
                    elif wp.static(LOWEST_MOVE):
                        if v == best and best_c == 0:
                            best_c = c
                    elif wp.static(RANDOM):
                        if v == best:
                            ntie += 1
            if wp.static(RANDOM):
                if ntie > 1:
                    # the k-th of the tied maxima in index order, k uniform in [0, ntie)
                    k = wp.randi(r, 0, ntie)
                    seen = int(0)
                    for c in range(wp.static(NCHOICE)):
                        if avail[c] == 1 and row[c] == best:
                            if seen == k:
                                best_c = c
                            seen += 1
            return best_c, best, r

        return greedy_choice

    greedy_train = greedy_rule(tie_rule_train)
    greedy_eval = greedy_rule(tie_rule_eval)
    EVAL_RANDOM = tie_rule_eval == "random"


    @wp.func
    def explore_choice(u: float, action_weight: float, avail: CHOICES):
        # Sample a choice with weight e per action and 1 per available option (options : actions = 1 : e).
        total = float(NUM_ACTIONS) * action_weight
        for k in range(wp.static(K)):
            if avail[NUM_ACTIONS + k] == 1:
                total += 1.0
        target = u * total
        acc = float(0.0)
        pick = int(NUM_ACTIONS - 1)
        found = int(0)
        for c in range(wp.static(NCHOICE)):
            w = action_weight
            if c >= NUM_ACTIONS:
                w = wp.where(avail[c] == 1, 1.0, 0.0)
            acc += w
            if found == 0 and w > 0.0 and acc > target:
                pick = c
                found = 1
        if found == 0:
            pick = NUM_ACTIONS - 1
        return pick


    @wp.kernel(module="unique")
    def _smdp_train(
        # in:
        next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
        tasks: Tasks,
        sets: OptionSets,
        params: Params,
        step: wp.array(dtype=wp.int32),  # (1,) primitive steps taken before this launch
        nstep: int,  # primitive steps of every learner in this launch
        # in/out:
        ln: Learners,
    ):
        l = wp.tid()
        nopt = tasks.nopt[l]
        set_id = tasks.optset[l]
        goal = tasks.goal[l]
        r = ln.rng[l]
        s = ln.state[l]
        o = ln.option[l]
        t0 = step[0]
        gamma = params.gamma
        lr = params.lr
        # The learner's scalars live in registers for the launch (written back at the end): in
        # memory each step's read-modify-write of them queued behind the Q stores.
        s0 = ln.opt_start[l]  # where the executing option started
        ret = ln.opt_return[l]  # its discounted reward so far
        disc = ln.opt_discount[l]  # gamma^tau
        tau = ln.opt_steps[l]
        ep = ln.episode_steps[l]
        last = ln.last_option[l]
        decisions = ln.decisions[l]
        picks = ln.option_picks[l]
        # Q(s0, o) of the executing option, kept equal to ln.q[l, s0, 5 + o]: only the intra-option
        # update at s0 and the option's own SMDP update write it.
        q_s0 = float(0.0)
        if o >= 0:
            q_s0 = ln.q[l, s0, NUM_ACTIONS + o]
        # The current state's registers, kept equal to memory at the top of every step.
        row, beta, pol, avail, moves = load_state(ln.q, l, sets, set_id, next_state, s, nopt)
        for t in range(nstep):
            # --- choose, when no option is executing: epsilon-greedy over actions + options
            a = int(0)
            first_step = False
            if o < 0:
                eps = linear_schedule(t0 + t, params.eps_start, params.eps_end, params.eps_steps)
                c = int(0)
                if wp.randf(r) < eps:
                    weight = float(1.0)
                    scheme = tasks.scheme[l]
                    if scheme == SCHEME_NU:
                        weight = tasks.ratio[l]
                    elif scheme == SCHEME_AE:
                        # AE: after option o_i the ratio is 1 : e * size(o_i) / mean size
                        weight = tasks.ratio[l]
                        if last >= 0:
                            weight = tasks.ratio[l] * sets.size_ratio[set_id, last]
                    c = explore_choice(wp.randf(r), weight, avail)
                else:
                    c, _v, r = greedy_train(row, avail, r)
                decisions += 1
                if c >= NUM_ACTIONS:
                    o = c - NUM_ACTIONS
                    first_step = True
                    picks += 1
                    s0 = s
                    ret = 0.0
                    disc = 1.0
                    tau = 0
                    last = o
                else:
                    a = c
            if o >= 0:
                a = pick_opt(pol, o)
            # --- one primitive step; then every load of s' at once
            s_next = pick_move(moves, a)
            # (Q(s', .) as before this step's updates)
            nrow, nbeta, npol, navail, nmoves = load_state(ln.q, l, sets, set_id, next_state, s_next, nopt)
            wp.atomic_add(ln.visits, l, s_next, 1)  # no value read back: the step does not wait on it
            done = s_next == goal
            reward = wp.where(done, params.goal_reward, 0.0)
            v_next = max_value(nrow, navail)
            v_next = wp.where(done, 0.0, v_next)
            # Q(s, a) += lr * (r + gamma * max_c Q(s', c) - Q(s, a))   (a < 5: selected, not indexed,
            # so that the row stays in registers)
            for c in range(wp.static(NUM_ACTIONS)):
                if c == a:
                    row[c] = row[c] + lr * (reward + gamma * v_next - row[c])
                    ln.q[l, s, c] = row[c]
            # Intra-option updates: every option k executing at s (beta_k(s) = 0) whose policy takes a,
            # Q(s, k) += lr * (r + gamma * U(s', k) - Q(s, k)),
            # U(s', k) = (1 - beta_k(s')) Q(s', k) + beta_k(s') max_c Q(s', c).
            # The executing option's own first step is left to its SMDP update below.
            for k in range(wp.static(K)):
                if k < nopt and beta[k] == 0 and pol[k] == a and not (first_step and k == o):
                    u = v_next
                    if not done and nbeta[k] == 0:
                        u = nrow[NUM_ACTIONS + k]
                    row[NUM_ACTIONS + k] = row[NUM_ACTIONS + k] + lr * (reward + gamma * u - row[NUM_ACTIONS + k])
                    ln.q[l, s, NUM_ACTIONS + k] = row[NUM_ACTIONS + k]
            if o >= 0 and s == s0:
                q_s0 = pick_value(row, NUM_ACTIONS + o)  # Q(s0, o) after this step's updates
            if s_next == s:
                nrow = row  # a step that stays put: Q(s', .) is the row just updated
            # --- the executing option: accumulate, and at termination the SMDP update
            ep += 1
            cut = ep >= params.train_horizon
            if o >= 0:
                ret = ret + disc * reward
                disc = disc * gamma
                tau += 1
                if done or cut or pick_opt(nbeta, o) == 1 or tau >= params.max_option_steps:
                    # Q(s0, o) += lr * (R + gamma^tau max_c Q(s', c) - Q(s0, o))
                    q_s0 = q_s0 + lr * (ret + disc * v_next - q_s0)
                    ln.q[l, s0, NUM_ACTIONS + o] = q_s0
                    if s0 == s_next:
                        for k in range(wp.static(K)):
                            if k == o:
                                nrow[NUM_ACTIONS + k] = q_s0
                    o = -1
            s = s_next
            row = nrow
            beta = nbeta
            pol = npol
            avail = navail
            moves = nmoves
            if done or cut:
                s = tasks.start[l]
                ep = 0
                o = -1
                row, beta, pol, avail, moves = load_state(ln.q, l, sets, set_id, next_state, s, nopt)
        ln.state[l] = s
        ln.option[l] = o
        ln.rng[l] = r
        ln.opt_start[l] = s0
        ln.opt_return[l] = ret
        ln.opt_discount[l] = disc
        ln.opt_steps[l] = tau
        ln.episode_steps[l] = ep
        ln.last_option[l] = last
        ln.decisions[l] = decisions
        ln.option_picks[l] = picks


    @wp.kernel(module="unique")
    def _smdp_evaluate(
        # in:
        next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
        tasks: Tasks,
        sets: OptionSets,
        params: Params,
        q: wp.array3d(dtype=float),  # (L, nstate, 5 + K)
        rng: wp.array(dtype=wp.uint32),  # (L,) the learners' training RNG states (read only)
        horizon: int,  # primitive steps at most
        # out:
        return_out: wp.array(dtype=float),  # (L,) discounted return of the greedy policy
        steps_out: wp.array(dtype=wp.int32),  # (L,) primitive steps taken (horizon if the goal is not reached)
    ):
        # Greedy policy from the start; options run to termination or to the cap; return = R gamma^(t - 1)
        # at the goal. The random tie rule draws from its own stream, rand_init(rng[l], EVAL_STREAM):
        # the training stream is not advanced. Each state's loads are issued together, as in training.
        l = wp.tid()
        nopt = tasks.nopt[l]
        set_id = tasks.optset[l]
        goal = tasks.goal[l]
        s = tasks.start[l]
        r = wp.uint32(0)
        if wp.static(EVAL_RANDOM):
            r = wp.rand_init(wp.int32(rng[l]), EVAL_STREAM)
        o = int(-1)
        g = float(0.0)
        discount = float(1.0)
        taken = horizon
        tau = int(0)
        row, beta, pol, avail, moves = load_state(q, l, sets, set_id, next_state, s, nopt)
        for t in range(horizon):
            a = int(0)
            if o < 0:
                c, _v, r = greedy_eval(row, avail, r)
                if c >= NUM_ACTIONS:
                    o = c - NUM_ACTIONS
                    tau = 0
                a = c
            if o >= 0:
                a = pick_opt(pol, o)
            s = pick_move(moves, a)
            tau += 1
            if s == goal:
                g = params.goal_reward * discount
                taken = t + 1
                break
            row, beta, pol, avail, moves = load_state(q, l, sets, set_id, next_state, s, nopt)
            discount *= params.gamma
            if o >= 0:
                if pick_opt(beta, o) == 1 or tau >= params.max_option_steps:
                    o = -1
        return_out[l] = g
        steps_out[l] = taken

    return types.SimpleNamespace(train=_smdp_train, evaluate=_smdp_evaluate)
