"""Forced alignment by Viterbi over frame class scores with a left-to-right HMM.

Each phone is a chain of its class states (classes.phone_states); each state is a chain of
`min_frames` nodes, the last with a self-loop, so a phone lasts at least `min_frames` frames
(its states share them). Silences ('') are optional: one node with a self-loop that the path may
skip. Transitions are free; only the emissions score a path (a hybrid HMM: log posterior minus
a scaled log prior)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .classes import N_CLASSES, SILENCE_ID, WILDCARD, phone_states

NEG = -1e30


@dataclass
class Graph:
    node_class: np.ndarray  # (N,) class id per node, WILDCARD for "any speech class"
    node_phone: np.ndarray  # (N,) index into the phone list
    self_loop: np.ndarray  # (N,) bool
    skip_src: np.ndarray  # (N,) node whose score may jump straight here (skipping a silence), or -1
    starts: np.ndarray  # nodes a path may start in
    ends: np.ndarray  # nodes a path may end in
    phones: list[str]


def normalise_phones(phones: list[str]) -> list[str]:
    """Optional silence at both ends and no two silences in a row."""
    out = [""]
    for p in phones:
        if p == "" and out[-1] == "":
            continue
        out.append(p)
    if out[-1] != "":
        out.append("")
    return out


def build_graph(phones: list[str], min_frames: int = 2) -> Graph:
    """`phones` as given (normalise_phones first for edge silences); '' entries are optional."""
    cls, owner, loop, skip = [], [], [], []
    optional_entry: list[tuple[int, int]] = []  # (first node of a silence, node before it)
    for i, p in enumerate(phones):
        states = phone_states(p)
        if not states:
            optional_entry.append((len(cls), len(cls) - 1))
            cls.append(SILENCE_ID)
            owner.append(i)
            loop.append(True)
            skip.append(-1)
            continue
        per_state = max(1, int(np.ceil(min_frames / len(states))))
        for c in states:
            for k in range(per_state):
                cls.append(c)
                owner.append(i)
                loop.append(k == per_state - 1)
                skip.append(-1)
    n = len(cls)
    for first, before in optional_entry:
        after = first + 1
        if after < n and before >= 0:
            skip[after] = before  # the node after the silence can be entered from the one before it
    starts = [0]
    if phones and phone_states(phones[0]) == () and n > 1:
        starts.append(1)
    ends = [n - 1]
    if phones and phone_states(phones[-1]) == () and n > 1:
        ends.append(n - 2)
    return Graph(np.array(cls, np.int64), np.array(owner, np.int64), np.array(loop, bool),
                 np.array(skip, np.int64), np.array(starts), np.array(ends), list(phones))


def node_scores(log_scores: np.ndarray, graph: Graph) -> np.ndarray:
    """(T, C) class log scores -> (T, N) node log scores; WILDCARD = log-sum-exp of the speech classes."""
    speech = np.delete(log_scores, SILENCE_ID, axis=1)
    m = speech.max(axis=1, keepdims=True)
    wild = (m + np.log(np.exp(speech - m).sum(axis=1, keepdims=True)))[:, 0]
    cols = np.where(graph.node_class == WILDCARD, 0, graph.node_class)
    out = log_scores[:, cols]
    if np.any(graph.node_class == WILDCARD):
        out[:, graph.node_class == WILDCARD] = wild[:, None]
    return out


def viterbi(emissions: np.ndarray, graph: Graph) -> np.ndarray:
    """Best node per frame, (T,) int64. emissions: (T, N) log scores. Raises ValueError when the
    audio has fewer frames than the graph's compulsory nodes."""
    T, N = emissions.shape
    ar = np.arange(N)
    loop_pen = np.where(graph.self_loop, 0.0, NEG)
    skip_idx = np.maximum(graph.skip_src, 0)
    skip_pen = np.where(graph.skip_src >= 0, 0.0, NEG)
    delta = np.full(N, NEG)
    delta[graph.starts] = emissions[0, graph.starts]
    back = np.zeros((T, N), np.int8)  # 0 stay, 1 from the previous node, 2 from skip_src
    cand = np.full((3, N), NEG)
    for t in range(1, T):
        np.add(delta, loop_pen, out=cand[0])
        cand[1, 1:] = delta[:-1]
        np.add(delta[skip_idx], skip_pen, out=cand[2])
        choice = cand.argmax(axis=0)
        back[t] = choice
        delta = cand[choice, ar] + emissions[t]
    end_scores = np.full(N, NEG)
    end_scores[graph.ends] = delta[graph.ends]
    node = int(np.argmax(end_scores))
    if end_scores[node] <= NEG / 2:
        raise ValueError(f"{T} frames are too few for the {N} HMM nodes of {len(graph.phones)} phones")
    path = np.empty(T, np.int64)
    for t in range(T - 1, -1, -1):
        path[t] = node
        c = back[t, node]
        node = node if c == 0 else node - 1 if c == 1 else int(graph.skip_src[node])
    return path


def segments(path: np.ndarray, graph: Graph, hop_s: float, duration_s: float) -> list[tuple[float, float, int]]:
    """Frames -> (start_s, end_s, phone index) of every phone the path visits, in order,
    covering [0, duration_s]; frame t spans [t*hop, (t+1)*hop)."""
    owner = graph.node_phone[path]
    change = np.flatnonzero(np.diff(owner)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(owner)]])
    out = []
    for s, e in zip(starts, ends):
        out.append((s * hop_s, e * hop_s, int(owner[s])))
    if out:
        first = out[0]
        out[0] = (0.0, first[1], first[2])
        last = out[-1]
        out[-1] = (last[0], max(duration_s, last[0]), last[2])
    return out


def align_scores(log_scores: np.ndarray, phones: list[str], hop_s: float, duration_s: float,
                 min_frames: int = 2) -> list[tuple[float, float, int]]:
    """Align `phones` (already normalised) to (T, C) class log scores; the minimum duration is
    lowered, down to one frame a state, when the audio is too short for it. Returns segments
    with indices into `phones`; phones the path skips (optional silences) are absent."""
    if log_scores.ndim != 2 or log_scores.shape[1] != N_CLASSES:
        raise ValueError(f"class scores must be (T, {N_CLASSES}), got {log_scores.shape}")
    for m in range(min_frames, 0, -1):
        graph = build_graph(phones, m)
        compulsory = len(graph.node_class) - sum(1 for p in phones if phone_states(p) == ())
        if compulsory <= len(log_scores):
            path = viterbi(node_scores(log_scores, graph), graph)
            return segments(path, graph, hop_s, duration_s)
    # Fewer frames than phones: share the audio out evenly among the spoken phones.
    spoken = [i for i, p in enumerate(phones) if phone_states(p) != ()]
    edges = np.linspace(0.0, duration_s, len(spoken) + 1)
    return [(float(edges[k]), float(edges[k + 1]), i) for k, i in enumerate(spoken)]
