"""The CNF of a layering instance (paper Sec. 6.2): order-encoded layers, order-encoded pin
lengths as unit soft clauses, redundant parity clauses, and symmetry breaking.

Used by :mod:`mechhw.design.layering`, which re-exports :class:`Encoding`. Variables are
python-sat's signed ints; variable 1 is the constant true.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mechhw.design.layering import Instance


class Encoding:
    """CNF of "a valid assignment with m layers" in the order encoding.

    Variable 1 is the constant true. ``x[i, k]`` (n, m+1) holds the literal of
    "layer(i) >= k": column 0 is true (1), column m false (-1). Pin lengths are order-encoded
    too: ``e[q, j-1]`` (Q, m-1) is forced true when ``|layer(a_q) - layer(b_q)| >= j``, so the
    least number of true ``e`` is the least total pin length; their negations are the unit
    soft clauses. (Unit softs on the distance let a core-guided solver take each forced unit
    of length at once; per-step "ends differ" softs were orders of magnitude slower.)
    ``p`` (n,) are the parity variables of :meth:`_parity`; ``offset`` is the cost already
    fixed by :meth:`harden_unit_lengths` (the least pin length is ``offset`` plus the least
    number of violated ``soft``).
    """

    def __init__(self, inst: Instance, m: int):
        n = inst.n
        self.m = m
        inner = (2 + np.arange(n * (m - 1))).reshape(n, m - 1) if m > 1 else np.zeros((n, 0), int)
        self.x = np.concatenate([np.ones((n, 1), int), inner, -np.ones((n, 1), int)], 1)
        self.top = 1 + n * (m - 1)
        x = self.x
        blocks = [np.array([[1]])]
        if m > 2:  # layer >= k+1 implies layer >= k
            blocks.append(np.stack([-x[:, 2:m], x[:, 1:m - 1]], -1).reshape(-1, 2))
        k = np.arange(m)
        e = inst.collide
        if len(e):  # not both in layer k: ~(l_i >= k & l_i < k+1 & l_j >= k & l_j < k+1)
            a, b = e[:, 0, None], e[:, 1, None]
            blocks.append(np.stack([-x[a, k], x[a, k + 1], -x[b, k], x[b, k + 1]], -1).reshape(-1, 4))
        t = inst.triples()
        if len(t):  # d -> c below a and b; ~d -> c above a and b
            d = self.top + 1 + np.arange(len(t))
            self.top += len(t)
            a, b, c = t[:, 0, None], t[:, 1, None], t[:, 2, None]
            dd = np.broadcast_to(d[:, None], (len(t), m))
            for cl in ([-dd, -x[c, k], x[a, k + 1]], [-dd, -x[c, k], x[b, k + 1]],
                       [dd, -x[a, k], x[c, k + 1]], [dd, -x[b, k], x[c, k + 1]]):
                blocks.append(np.stack(cl, -1).reshape(-1, 3))
        Q = len(inst.pin_a)
        self.e = (self.top + 1 + np.arange(Q * (m - 1))).reshape(Q, m - 1)
        self.top += self.e.size
        if self.e.size:
            a, b = inst.pin_a[:, None], inst.pin_b[:, None]
            for j in range(1, m):  # la >= k + j and lb <= k (or swapped) -> e_j
                kk = np.arange(m - j)
                ej = np.broadcast_to(self.e[:, j - 1, None], (Q, m - j))
                blocks.append(np.stack([-x[a, kk + j], x[b, kk + 1], ej], -1).reshape(-1, 3))
                blocks.append(np.stack([-x[b, kk + j], x[a, kk + 1], ej], -1).reshape(-1, 3))
            if m > 2:
                blocks.append(np.stack([-self.e[:, 1:], self.e[:, :-1]], -1).reshape(-1, 2))
        self.clauses = blocks
        self.soft = -self.e.ravel()
        self.offset = 0
        self._pa, self._pb = np.asarray(inst.pin_a, int), np.asarray(inst.pin_b, int)
        self._parity(inst)

    def _parity(self, inst: Instance) -> None:
        """Redundant parity clauses: ``p[i]`` is "layer(i) is odd", and a pin of length
        exactly j has ends of equal parity when j is even, of different parity when j is odd.

        Every valid assignment with exact distances (``e[q, j-1]`` true iff the length is
        >= j) satisfies them, so the optimum is unchanged; they let CDCL refute an odd cycle
        of unit-length pins by 2-SAT reasoning on p instead of by case splits on layers.
        """
        n, m, x = inst.n, self.m, self.x
        self.p = self.top + 1 + np.arange(n)
        self.top += n
        k = np.arange(m)
        sign = np.where(k % 2 == 1, 1, -1)  # exactly layer k -> p is (k odd)
        self.clauses.append(np.stack([-x[:, k], x[:, k + 1], sign * self.p[:, None]], -1).reshape(-1, 3))
        Q = len(inst.pin_a)
        if Q == 0:
            return
        one = np.ones((Q, 1), int)
        E = np.concatenate([one, self.e, -one], 1)  # E[q, j]: "length >= j", j = 0..m
        pa = np.broadcast_to(self.p[inst.pin_a][:, None], (Q, m))
        pb = np.broadcast_to(self.p[inst.pin_b][:, None], (Q, m))
        lo, hi = E[:, :m], E[:, 1:]
        odd = (k % 2 == 1)[None, :]
        # length exactly j: even j -> pa == pb, odd j -> pa != pb
        s1 = np.where(odd, pb, -pb)
        self.clauses.append(np.stack([-lo, hi, pa, s1], -1).reshape(-1, 4))
        self.clauses.append(np.stack([-lo, hi, -pa, -s1], -1).reshape(-1, 4))

    def harden_unit_lengths(self, differ: np.ndarray) -> None:
        """Pins whose ends must differ (``differ`` (E, 2) from :meth:`Instance.differ_edges`)
        have length >= 1 in every solution: make that first distance literal a hard unit and
        drop its soft clause; ``offset`` counts them (cost = offset + violated softs)."""
        if self.m < 2 or not len(differ) or not self.e.size:
            return
        key = lambda a, b: np.minimum(a, b) * (len(self.x) + 1) + np.maximum(a, b)
        forced = np.isin(key(self._pa, self._pb), key(differ[:, 0], differ[:, 1]))
        self.clauses.append(self.e[forced, 0][:, None])
        self.soft = self.soft[~np.isin(self.soft, -self.e[forced, 0])]
        self.offset += int(forced.sum())

    def break_reversal(self, i: int) -> None:
        """Keep one of each mirrored pair of solutions (layer -> m-1-layer maps every
        solution to one of equal cost): demand layer(i) <= (m-1) // 2."""
        h = (self.m - 1) // 2 + 1
        if h < self.m:
            self.clauses.append(np.array([[-self.x[i, h]]]))

    def hard(self) -> list[list[int]]:
        """The hard clauses as lists of ints (python-sat's input), constants folded: a clause
        holding the true literal 1 is dropped, the false literal -1 is removed."""
        out: list[list[int]] = [[1]]
        for b in self.clauses:
            keep = ~np.any(b == 1, 1)
            out.extend([[v for v in row if v != -1] for row in b[keep].tolist()])
        return out

    def decode(self, model) -> np.ndarray:
        """Layers (n,) int from a model (list of signed ints, python-sat's form)."""
        val = np.zeros(self.top + 1, bool)
        mod = np.asarray(model, int)
        mod = mod[np.abs(mod) <= self.top]
        val[np.abs(mod)] = mod > 0
        inner = self.x[:, 1:self.m]
        return val[inner].sum(1).astype(int) if inner.size else np.zeros(len(self.x), int)

    def layer_vars(self) -> np.ndarray:
        """The variables (n*(m-1),) that determine the assignment (for blocking clauses)."""
        return self.x[:, 1:self.m].ravel()
