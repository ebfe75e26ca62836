// NAMED BASELINE (benchmarks only): src/atsp/atsp.cpp as of session 4 (main at
// c8e866f), unchanged except for the namespace bubble::atsp_s4.
// bubble::atsp — LKH-style iterated local search for the asymmetric TSP.
//
// Why directly on the directed tour rather than through the Jonker–Volgenant
// 2n-node symmetric transformation that LKH uses: at planner sizes (n ~ 10..60)
// the transformation doubles the node count and most of LK's work goes into the
// fixed edges; reversal-free moves keep the tour an array of n nodes and every
// move an O(segment) rotation.
//
// The move: remove (t1,t2), (b,b'), (c,c') in tour order t1 t2..b b'..c c'..t1,
// add (t1,b'), (b,c'), (c,t2): the two segments [t2..b] and [b'..c] swap
// places — the only pure 3-opt reconnection that keeps every segment's
// direction ("or-3opt"; Or-opt segment insertion is its special case of a short
// segment). The LK idea (Lin & Kernighan 1973; Kanellakis & Papadimitriou 1980
// for the ATSP) chains them: if no closing move improves, the best open move is
// applied tentatively, its closing edge (c,t2) becomes the next edge to break,
// and the search continues from c while the cumulative gain stays positive.
// Positive partial gains prune the candidate loops.
//
// Planner costs (path lengths on a map) are nearly symmetric, where reversals
// matter: each chain step also tries the 2-opt move t1 -> b with the segment
// t2..b reversed (pending edge t2 -> succ b). Its exact gain on the asymmetric
// matrix is O(1) from prefix sums of forward-minus-backward edge costs along the
// tour (the evaluation of Johnson & McGeoch's ATSP study), recomputed lazily
// after a tour change. At n = 30 this 2-opt-in-the-chain search reaches the
// best-known tour in ~2x fewer trials than separate reversal passes did.
// A third move per step (session 4) reverses and moves a segment of any length
// in front of t2 (t1 -> b, y' -> t2, y -> succ b, y' from t2's in-candidates):
// the failing local optima at n = 30 differ from the best-known tours by such
// moved, reversed segments.
#include "atsp_s4.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <sstream>
#include <string>

#include "bubble/core/error.hpp"

namespace bubble::atsp_s4 {

const char* toString(TourStatus status) {
  switch (status) {
    case TourStatus::Optimal: return "Optimal";
    case TourStatus::Heuristic: return "Heuristic";
    case TourStatus::Infeasible: return "Infeasible";
    case TourStatus::Timeout: return "Timeout";
    case TourStatus::InvalidInput: return "InvalidInput";
  }
  return "Unknown";
}

void AtspParams::validate() const {
  BUBBLE_CHECK_PARAM(max_trials >= 0, "AtspParams.max_trials", max_trials);
  BUBBLE_CHECK_PARAM(min_auto_trials >= 1, "AtspParams.min_auto_trials", min_auto_trials);
  BUBBLE_CHECK_PARAM(trials_per_node >= 1, "AtspParams.trials_per_node", trials_per_node);
  BUBBLE_CHECK_PARAM(max_stall_trials >= 0, "AtspParams.max_stall_trials", max_stall_trials);
  BUBBLE_CHECK_PARAM(restart_stall_trials >= 0, "AtspParams.restart_stall_trials",
                     restart_stall_trials);
  BUBBLE_CHECK_PARAM(restart_noise >= 0.0 && std::isfinite(restart_noise), "AtspParams.restart_noise",
                     restart_noise);
  BUBBLE_CHECK_PARAM(time_limit_s > 0.0 && !std::isnan(time_limit_s), "AtspParams.time_limit_s",
                     time_limit_s);
  BUBBLE_CHECK_PARAM(exact_max_n >= 0 && exact_max_n <= 16, "AtspParams.exact_max_n", exact_max_n);
  BUBBLE_CHECK_PARAM(candidates >= 1 && candidates <= 64, "AtspParams.candidates", candidates);
  BUBBLE_CHECK_PARAM(inner_candidates >= 1 && inner_candidates <= 64, "AtspParams.inner_candidates",
                     inner_candidates);
  BUBBLE_CHECK_PARAM(in_candidates >= 0 && in_candidates <= 64, "AtspParams.in_candidates",
                     in_candidates);
  BUBBLE_CHECK_PARAM(kick_window >= 4, "AtspParams.kick_window", kick_window);
  BUBBLE_CHECK_PARAM(max_depth >= 1 && max_depth <= 10, "AtspParams.max_depth", max_depth);
  BUBBLE_CHECK_PARAM(!std::isnan(target_cost), "AtspParams.target_cost", target_cost);
}

AtspParams AtspParams::replanning() {
  AtspParams p;
  p.max_trials = 0;  // automatic: max(min_auto_trials, trials_per_node * n)
  p.trials_per_node = 5;
  // The reversed-segment 3-opt move and single-node Or-opt: at n = 30 they
  // give the session-3 hit rate in 120 instead of 210 trials.
  p.in_candidates = 3;
  p.forward_insertion = true;
  p.min_auto_trials = 100;
  p.max_depth = 1;
  return p;
}

namespace {

using Clock = std::chrono::steady_clock;

double secondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// splitmix64 (Steele, Lea & Flood 2014): tiny, fast, and the same stream on
/// every platform, unlike std::uniform_int_distribution.
struct Rng {
  std::uint64_t state;
  explicit Rng(std::uint64_t seed) : state(seed) {}
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  /// Uniform in [0, n), n >= 1 (multiply-shift; bias < 2^-32 for our n).
  int below(int n) {
    return static_cast<int>(((next() >> 32) * static_cast<std::uint64_t>(n)) >> 32);
  }
};

void checkSquare(Eigen::Index rows, Eigen::Index cols) {
  if (rows != cols) {
    std::ostringstream os;
    os << "costs must be a square matrix, got " << rows << " x " << cols;
    bubble::detail::throwInvalidArgumentMessage(os.str());
  }
}

void checkCosts(const Eigen::MatrixXd& costs) {
  checkSquare(costs.rows(), costs.cols());
  const Eigen::Index n = costs.rows();
  for (Eigen::Index j = 0; j < n; ++j) {
    for (Eigen::Index i = 0; i < n; ++i) {
      if (i == j) continue;
      const double v = costs(i, j);
      if (std::isnan(v) || v == -std::numeric_limits<double>::infinity()) {
        std::ostringstream os;
        os << "costs(" << i << ", " << j << ") = " << bubble::detail::formatValue(v)
           << " is invalid (requires a finite value or +inf for a forbidden edge)";
        bubble::detail::throwInvalidArgumentMessage(os.str());
      }
    }
  }
}

void checkStart(int start, Eigen::Index n) {
  if (start < 0 || start >= n) {
    std::ostringstream os;
    os << "start = " << start << " is invalid (requires 0 <= start < " << n << ")";
    bubble::detail::throwInvalidArgumentMessage(os.str());
  }
}

void checkPermutation(const std::vector<int>& order, Eigen::Index n) {
  if (static_cast<Eigen::Index>(order.size()) != n) {
    bubble::detail::throwInvalidArgumentMessage("order has " + std::to_string(order.size()) +
                                                " entries, the matrix " + std::to_string(n) +
                                                " nodes");
  }
  std::vector<char> seen(static_cast<std::size_t>(n), 0);
  for (int v : order) {
    if (v < 0 || v >= n || seen[static_cast<std::size_t>(v)]) {
      bubble::detail::throwInvalidArgumentMessage("order is not a permutation of 0..n-1 (node " +
                                                  std::to_string(v) + ")");
    }
    seen[static_cast<std::size_t>(v)] = 1;
  }
}

void rotateTo(std::vector<int>& order, int first) {
  const auto it = std::find(order.begin(), order.end(), first);
  std::rotate(order.begin(), it, order.end());
}

}  // namespace

double closedTourCost(const Eigen::MatrixXd& costs, const std::vector<int>& order) {
  checkSquare(costs.rows(), costs.cols());
  checkPermutation(order, costs.rows());
  if (order.size() < 2) return 0.0;
  double c = 0.0;
  for (std::size_t i = 0; i < order.size(); ++i) {
    c += costs(order[i], order[(i + 1) % order.size()]);
  }
  return c;
}

double openTourCost(const Eigen::MatrixXd& costs, const std::vector<int>& order) {
  checkSquare(costs.rows(), costs.cols());
  checkPermutation(order, costs.rows());
  double c = 0.0;
  for (std::size_t i = 0; i + 1 < order.size(); ++i) c += costs(order[i], order[i + 1]);
  return c;
}

namespace {
  // ---- Held–Karp -------------------------------------------------------------
  /// Exact closed tour on d-like costs taken straight from `c` (inf allowed).
double heldKarp(const Eigen::MatrixXd& c, int zero_column, std::vector<int>& order,
                std::vector<double>& hk) {
    const int nn = static_cast<int>(c.rows());
    order.clear();
    if (nn == 1) { order.push_back(0); return 0.0; }
    auto cost = [&](int i, int j) { return j == zero_column ? 0.0 : c(i, j); };
    const int m = nn - 1;  // nodes 1..m as bits 0..m-1
    const std::size_t full = (std::size_t{1} << m) - 1;
    const double inf = std::numeric_limits<double>::infinity();
    hk.assign((full + 1) * static_cast<std::size_t>(m), inf);
    auto cell = [&](std::size_t S, int j) -> double& { return hk[S * m + j]; };
    for (int j = 0; j < m; ++j) cell(std::size_t{1} << j, j) = cost(0, j + 1);
    for (std::size_t S = 1; S <= full; ++S) {
      for (int j = 0; j < m; ++j) {
        if (!(S >> j & 1)) continue;
        const double base = cell(S, j);
        if (base == inf) continue;
        for (int t = 0; t < m; ++t) {
          if (S >> t & 1) continue;
          const double v = base + cost(j + 1, t + 1);
          double& dst = cell(S | (std::size_t{1} << t), t);
          if (v < dst) dst = v;
        }
      }
    }
    double best = inf;
    int last = 0;
    for (int j = 0; j < m; ++j) {
      const double v = cell(full, j) + cost(j + 1, 0);
      if (v < best) { best = v; last = j; }
    }
    // Walk back: the predecessor reproduces the stored value exactly.
    std::vector<int> rev;
    std::size_t S = full;
    int j = last;
    if (best == inf) {
      order.resize(nn);
      std::iota(order.begin(), order.end(), 0);
      return inf;
    }
    while (true) {
      rev.push_back(j + 1);
      const std::size_t R = S & ~(std::size_t{1} << j);
      if (R == 0) break;
      int pj = -1;
      for (int i = 0; i < m; ++i) {
        if (!(R >> i & 1)) continue;
        if (cell(R, i) + cost(i + 1, j + 1) == cell(S, j)) { pj = i; break; }
      }
      S = R;
      j = pj;
    }
    order.push_back(0);
    order.insert(order.end(), rev.rbegin(), rev.rend());
    return best;
  }

}  // namespace

// ---------------------------------------------------------------------------

struct AtspSolver::Impl {
  // Problem in row-major form with forbidden edges replaced by a penalty that
  // exceeds any difference between tours without forbidden edges.
  int n = 0;
  std::vector<double> d;
  double eps = 0.0;
  int k = 0;
  std::vector<int> cand;  // n * k out-candidates, smallest AP reduced cost first
  // n * k3 in-candidates (i -> j with the smallest reduced costs into j) and
  // their costs, for the 3-opt move whose second new edge enters t2.
  int k3 = 0;
  std::vector<int> candIn;
  std::vector<double> candInCost, minIn;
  bool forward_insertion = true;
  std::vector<double> candCost;  // D(i, cand[i * k + r]), contiguous for the hot loops
  // Smallest cost among the first k (minOut) and the first k2 (minInner)
  // candidates of each node: a gain bound that skips a whole candidate loop
  // when no candidate can give a positive partial gain (exact pruning: the
  // loop would have rejected every candidate).
  std::vector<double> minOut, minInner;
  double maxRem = 0.0;  // largest entry of rem[0], rem[1]
  std::vector<double> u, v;  // assignment duals

  std::vector<int> tour, pos, best, runBest;
  std::vector<int> queue;
  std::vector<char> queued;
  int q_head = 0, q_size = 0;
  std::vector<int> tmp;
  bool reverse_insertion = true;
  int k2 = 0;  // candidates tried for the second new edge of a segment swap
  bool chain_reversals = true;  // 2-opt steps inside the LK chain
  // Tour edits bump tour_version; the prefix sums and the removal gains of the
  // reversed insertion are recomputed lazily when their version is stale.
  unsigned tour_version = 1, sums_version = 0, rem_version = 0;
  // Nodes whose tour neighbourhood changed since the last reversal passes: the
  // passes look only around them (the don't-look-bit idea for full passes).
  std::vector<int> dirty, work;
  std::vector<char> dirtyFlag;
  std::vector<double> S;       // prefix sums of forward minus backward tour edges
  std::vector<double> rem[2];  // removal gains of reversed segments of 2 and 3 nodes
  std::vector<double> remOne;  // removal gain of the node at each position
  std::vector<int> touched;

  struct Swap { int p, lx, ly; };
  std::vector<Swap> log;
  std::vector<std::pair<int, int>> added;  // edges added by the current chain

  std::vector<double> hk;  // Held–Karp table

  double D(int i, int j) const { return d[static_cast<std::size_t>(i) * n + j]; }
  int succ(int v) const { const int p = pos[v] + 1; return tour[p == n ? 0 : p]; }
  int pred(int v) const { const int p = pos[v]; return tour[p == 0 ? n - 1 : p - 1]; }
  int at(int p) const { return tour[p % n]; }
  /// x in (-n, n) -> [0, n) without a division (hot loops).
  int wrap(int x) const { return x < 0 ? x + n : x; }

  // ---- setup ---------------------------------------------------------------
  /// Copies `costs` (already validated) into d, penalising +inf. Returns false
  /// if there is no finite off-diagonal entry at all.
  bool load(const Eigen::MatrixXd& costs, int zero_column) {
    n = static_cast<int>(costs.rows());
    d.assign(static_cast<std::size_t>(n) * n, 0.0);
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        if (i == j) continue;
        const double v = (j == zero_column) ? 0.0 : costs(i, j);
        d[static_cast<std::size_t>(i) * n + j] = v;
        if (std::isfinite(v)) { lo = std::min(lo, v); hi = std::max(hi, v); }
      }
    }
    if (!(lo <= hi)) return false;
    // A tour with m forbidden edges costs >= m*P + (n-m)*lo; any tour without
    // costs <= n*hi: P > n*(hi-lo) + |hi| makes fewer forbidden edges better.
    const double penalty = n * (hi - lo) + std::abs(hi) + std::abs(lo) + 1.0;
    for (double& v : d) {
      if (!std::isfinite(v)) v = penalty;
    }
    for (int i = 0; i < n; ++i) d[static_cast<std::size_t>(i) * n + i] = penalty;
    eps = 1e-12 * penalty;
    return true;
  }

  /// Assignment-problem duals (Hungarian method, shortest augmenting paths,
  /// O(n^3)): u, v with D(i,j) - u_i - v_j >= 0, zero on an optimal assignment.
  /// The AP is the classic ATSP relaxation, and its reduced costs rank the
  /// edges of good tours far better than raw costs — the ATSP counterpart of
  /// LKH's alpha-nearness from 1-trees (Helsgaun 2000, Sec. 4.1).
  void assignmentDuals() {
    const double inf = std::numeric_limits<double>::infinity();
    u.assign(n + 1, 0.0);
    v.assign(n + 1, 0.0);
    std::vector<int> match(n + 1, 0), way(n + 1, 0);
    std::vector<double> minv(n + 1);
    std::vector<char> used(n + 1);
    for (int i = 1; i <= n; ++i) {
      match[0] = i;
      int j0 = 0;
      std::fill(minv.begin(), minv.end(), inf);
      std::fill(used.begin(), used.end(), 0);
      do {
        used[j0] = 1;
        const int i0 = match[j0];
        double delta = inf;
        int j1 = 0;
        const double* row = &d[static_cast<std::size_t>(i0 - 1) * n];  // row[j - 1] = D(i0-1, j-1)
        const double ui0 = u[i0];
        for (int j = 1; j <= n; ++j) {
          if (used[j]) continue;
          const double cur = row[j - 1] - ui0 - v[j];
          if (cur < minv[j]) { minv[j] = cur; way[j] = j0; }
          if (minv[j] < delta) { delta = minv[j]; j1 = j; }
        }
        for (int j = 0; j <= n; ++j) {
          if (used[j]) { u[match[j]] += delta; v[j] -= delta; }
          else minv[j] -= delta;
        }
        j0 = j1;
      } while (match[j0] != 0);
      do {
        const int j1 = way[j0];
        match[j0] = match[j1];
        j0 = j1;
      } while (j0 != 0);
    }
  }

  void buildCandidates(int want, int inner_want, int in_want) {
    k = std::min(want, n - 1);
    k2 = std::min(k, inner_want);
    k3 = std::min(in_want, n - 1);
    cand.resize(static_cast<std::size_t>(n) * k);
    assignmentDuals();
    // Top k of each row by (reduced cost, cost, index), kept sorted by
    // insertion: O(nk) per row instead of a comparator sort that recomputes keys.
    struct Key { double rc, c; int j; };
    auto before = [](const Key& x, const Key& y) {
      if (x.rc != y.rc) return x.rc < y.rc;
      if (x.c != y.c) return x.c < y.c;
      return x.j < y.j;
    };
    std::vector<Key> top(static_cast<std::size_t>(std::max(k, k3)) + 1);
    for (int i = 0; i < n; ++i) {
      int m = 0;
      for (int j = 0; j < n; ++j) {
        if (j == i) continue;
        const Key key{D(i, j) - u[i + 1] - v[j + 1], D(i, j), j};
        if (m == k && !before(key, top[k - 1])) continue;
        int q = m < k ? m++ : k - 1;
        while (q > 0 && before(key, top[q - 1])) {
          top[q] = top[q - 1];
          --q;
        }
        top[q] = key;
      }
      for (int r = 0; r < k; ++r) cand[static_cast<std::size_t>(i) * k + r] = top[r].j;
    }
    // In-candidates: the same ranking down each column.
    candIn.resize(static_cast<std::size_t>(n) * k3);
    candInCost.resize(candIn.size());
    minIn.assign(n, std::numeric_limits<double>::infinity());
    for (int j = 0; j < n && k3 > 0; ++j) {
      int m = 0;
      for (int i = 0; i < n; ++i) {
        if (i == j) continue;
        const Key key{D(i, j) - u[i + 1] - v[j + 1], D(i, j), i};
        if (m == k3 && !before(key, top[k3 - 1])) continue;
        int q = m < k3 ? m++ : k3 - 1;
        while (q > 0 && before(key, top[q - 1])) {
          top[q] = top[q - 1];
          --q;
        }
        top[q] = key;
      }
      for (int r = 0; r < k3; ++r) {
        candIn[static_cast<std::size_t>(j) * k3 + r] = top[r].j;
        candInCost[static_cast<std::size_t>(j) * k3 + r] = top[r].c;
        minIn[j] = std::min(minIn[j], top[r].c);
      }
    }
    candCost.resize(cand.size());
    minOut.assign(n, std::numeric_limits<double>::infinity());
    minInner.assign(n, std::numeric_limits<double>::infinity());
    for (int i = 0; i < n; ++i) {
      for (int r = 0; r < k; ++r) {
        const double c = D(i, cand[static_cast<std::size_t>(i) * k + r]);
        candCost[static_cast<std::size_t>(i) * k + r] = c;
        minOut[i] = std::min(minOut[i], c);
        if (r < k2) minInner[i] = std::min(minInner[i], c);
      }
    }
  }

  void setTour(const std::vector<int>& order) {
    ++tour_version;
    tour = order;
    pos.resize(n);
    for (int p = 0; p < n; ++p) pos[tour[p]] = p;
  }

  /// Greedy matching on candidate edges (cheapest first, keep in/out degree <= 1
  /// and no subtour), then fragments joined nearest-head-first. Johnson &
  /// McGeoch report greedy as the best cheap start for ATSP local search.
  ///
  /// Edges are ranked by AP reduced cost. With `noise`, each key gets a random
  /// addition of up to `amplitude` times the mean candidate reduced cost: a
  /// different but still good start for every restart. Deep basins of the
  /// iterated search are entered from the unperturbed greedy tour (the same
  /// wrong local optimum for every seed on the hard n = 30 instances), so the
  /// restarts need starts that differ by more than a few edges.
  void construct(Rng* noise, double amplitude = 0.0) {
    std::vector<std::pair<double, int>> edges;
    edges.reserve(static_cast<std::size_t>(n) * k);
    double mean = 0.0;
    for (int i = 0; i < n; ++i)
      for (int r = 0; r < k; ++r) {
        const int j = cand[static_cast<std::size_t>(i) * k + r];
        const double key = D(i, j) - u[i + 1] - v[j + 1];
        edges.emplace_back(key, i * n + j);
        mean += key;
      }
    mean /= static_cast<double>(edges.size());
    if (noise) {
      for (auto& e : edges) {
        e.first += amplitude * mean * static_cast<double>(noise->next() >> 11) * 0x1.0p-53;
      }
    }
    std::sort(edges.begin(), edges.end());
    std::vector<int> nxt(n, -1), prv(n, -1), tail_of(n), head_of(n);
    // Each fragment is a path; head_of[tail] / tail_of[head] track its ends.
    for (int v = 0; v < n; ++v) { tail_of[v] = v; head_of[v] = v; }
    for (const auto& e : edges) {
      const int i = e.second / n, j = e.second % n;
      if (nxt[i] != -1 || prv[j] != -1) continue;
      // i is a tail, j a head; linking them closes a cycle iff they are ends of one path.
      if (head_of[i] == j) continue;
      const int h = head_of[i], t = tail_of[j];
      nxt[i] = j; prv[j] = i;
      tail_of[h] = t; head_of[t] = h;
    }
    std::vector<int> order;
    order.reserve(n);
    std::vector<char> used(n, 0);
    int v = 0;
    while (prv[v] != -1) v = prv[v];  // head of 0's fragment (fragments are paths)
    for (;;) {
      for (int u = v; u != -1; u = nxt[u]) { order.push_back(u); used[u] = 1; }
      if (static_cast<int>(order.size()) == n) break;
      const int last = order.back();
      int bestHead = -1;
      for (int h = 0; h < n; ++h) {
        if (used[h] || prv[h] != -1) continue;
        if (bestHead < 0 || D(last, h) < D(last, bestHead)) bestHead = h;
      }
      v = bestHead;
    }
    setTour(order);
  }

  // ---- moves ---------------------------------------------------------------
  /// Window starting at tour position p holds X (lx nodes) then Y (ly nodes):
  /// rewrite it as Y X. The only tour update of the search; O(lx + ly).
  void swapAdjacent(int p, int lx, int ly) {
    ++tour_version;
    const int L = lx + ly;
    tmp.resize(L);
    // Positions wrap with a compare, not a division (this is the search's
    // only tour update, run after every applied move).
    int q = p;
    for (int i = 0; i < L; ++i) {
      tmp[i] = tour[q];
      if (++q == n) q = 0;
    }
    q = p;
    for (int i = 0; i < L; ++i) {
      const int v = i < ly ? tmp[lx + i] : tmp[i - ly];
      tour[q] = v;
      pos[v] = q;
      if (++q == n) q = 0;
    }
  }

  /// Swap segments [t2..b] and [b2..c] (t2 = succ t1, b2 = succ b, c2 = succ c),
  /// choosing the cheapest of the three equivalent rotations. Logs the inverse.
  void applySwap(int t2, int b, int b2, int c, int c2) {
    const int r_b = wrap(pos[b] - pos[t2]);
    const int r_c = wrap(pos[c] - pos[t2]);
    const int l1 = r_b + 1, l2 = r_c - r_b, l3 = n - l1 - l2;
    Swap s;
    if (l1 + l2 <= l2 + l3 && l1 + l2 <= l3 + l1) s = {pos[t2], l1, l2};
    else if (l2 + l3 <= l3 + l1) s = {pos[b2], l2, l3};
    else s = {pos[c2], l3, l1};
    swapAdjacent(s.p, s.lx, s.ly);
    log.push_back(s);
  }

  bool isAdded(int i, int j) const {
    for (const auto& e : added) if (e.first == i && e.second == j) return true;
    return false;
  }

  void push(int v) {
    if (!dirtyFlag[v]) { dirtyFlag[v] = 1; dirty.push_back(v); }
    if (queued[v]) return;
    queued[v] = 1;
    int q = q_head + q_size;
    if (q >= n) q -= n;
    queue[q] = v;
    ++q_size;
  }
  int pop() {
    const int v = queue[q_head];
    if (++q_head == n) q_head = 0;
    --q_size;
    queued[v] = 0;
    return v;
  }

  /// One LK-style chain from t1 (breaking t1 -> succ t1). Returns true and
  /// leaves the improved tour in place, or restores the tour and returns false.
  bool improveFrom(int t1, int max_depth) {
    int t2 = succ(t1);
    double G = D(t1, t2);  // gain so far with the edge into t2 still open
    log.clear();
    added.clear();
    touched.clear();
    for (int step = 0; step < max_depth; ++step) {
      double bestOpen = eps;
      int bb = -1, bb2 = -1, bc = -1, bc2 = -1;
      bool bestIsRev = false;
      // Every move of this step needs G - D(t1, x) > eps for a candidate x.
      if (G - minOut[t1] <= eps) break;
      const int base = pos[t2];
      const int* ct1 = &cand[static_cast<std::size_t>(t1) * k];
      const double* cc1 = &candCost[static_cast<std::size_t>(t1) * k];
      if (chain_reversals) {
        // 2-opt step: new edge t1 -> b, the segment t2..b reversed, pending
        // edge t2 -> b2 (b2 = succ b). Exact gain in O(1) from prefix sums.
        for (int r1 = 0; r1 < k; ++r1) {
          const int b = ct1[r1];
          if (b == t2) continue;
          const double g1 = G - cc1[r1];
          if (g1 <= eps) continue;
          const int b2 = succ(b);
          if (isAdded(b, b2)) continue;
          ensureSums();  // lazily: most calls have no candidate left here
          const double open = g1 + D(b, b2) + segDiff(base, pos[b]);
          if (open - D(t2, b2) > eps) {
            applyReverse(base, wrap(pos[b] - base) + 1);
            for (int v : {t1, t2, b, b2}) touched.push_back(v);
            for (int v : touched) push(v);
            return true;
          }
          // 3-opt with the far segment reversed: t1 -> b, Y' = b..y2,
          // y2 -> t2, X = t2..y, y -> b2 (y = pred y2, y2 from t2's
          // in-candidates, strictly inside t2..b). Segment Y = y2..b moves in
          // front of X, reversed: Or-opt with reversal for segments of any
          // length. Measured at n = 30: with it and the single-node Or-opt,
          // 120 trials reach the hit rate 210 trials had without them
          // (docs/benchmarks.md, "## atsp").
          if (k3 > 0) {
            const int r_b = wrap(pos[b] - base);
            const double g1c = g1 + D(b, b2);
            if (r_b >= 2 && g1c - minIn[t2] > eps) {
              const int* ci = &candIn[static_cast<std::size_t>(t2) * k3];
              const double* cci = &candInCost[static_cast<std::size_t>(t2) * k3];
              for (int r2 = 0; r2 < k3; ++r2) {
                const double g2 = g1c - cci[r2];
                if (g2 <= eps) continue;
                const int y2 = ci[r2];
                const int r_y2 = wrap(pos[y2] - base);
                if (r_y2 < 1 || r_y2 > r_b - 1) continue;
                const int y = pred(y2);
                if (isAdded(y, y2)) continue;
                if (g2 + D(y, y2) - D(y, b2) + segDiff(pos[y2], pos[b]) > eps) {
                  applySwap(t2, y, y2, b, b2);
                  applyReverse(pos[y2], r_b - r_y2 + 1);
                  for (int v : {t1, t2, y, y2, b, b2}) touched.push_back(v);
                  for (int v : touched) push(v);
                  return true;
                }
              }
            }
          }
          if (open > bestOpen) { bestOpen = open; bb = b; bb2 = b2; bestIsRev = true; }
        }
      }
      for (int r1 = 0; r1 < k; ++r1) {
        const int b2 = ct1[r1];
        const double g1 = G - cc1[r1];
        if (g1 <= eps) continue;
        if (b2 == t2) continue;
        const int b = pred(b2);
        if (isAdded(b, b2)) continue;
        const int r_b2 = wrap(pos[b2] - base);
        const double g1b = g1 + D(b, b2);
        if (g1b - minInner[b] <= eps) continue;  // no c2 gives g2 > eps
        const int* cb = &cand[static_cast<std::size_t>(b) * k];
        const double* ccb = &candCost[static_cast<std::size_t>(b) * k];
        for (int r2 = 0; r2 < k2; ++r2) {
          const int c2 = cb[r2];
          const double g2 = g1b - ccb[r2];
          if (g2 <= eps) continue;
          if (c2 == b2) continue;
          const int c = pred(c2);
          const int r_c = wrap(pos[c] - base);
          // c must lie in [b2 .. t1) so the segments are t2..b, b2..c, c2..t1.
          if (r_c < r_b2 || r_c > n - 2) continue;
          if (isAdded(c, c2)) continue;
          const double open = g2 + D(c, c2);
          if (open - D(c, t2) > eps) {
            applySwap(t2, b, b2, c, c2);
            for (int v : {t1, t2, b, b2, c, c2}) touched.push_back(v);
            for (int v : touched) push(v);
            return true;
          }
          if (open > bestOpen) {
            bestOpen = open;
            bb = b; bb2 = b2; bc = c; bc2 = c2;
            bestIsRev = false;
          }
        }
      }
      if (bb < 0 || step + 1 == max_depth) break;
      // Tentative step: apply the most promising non-closing move and make its
      // pending closing edge the next edge to break.
      if (bestIsRev) {
        applyReverse(base, wrap(pos[bb] - base) + 1);
        added.emplace_back(t1, bb);
        for (int v : {t1, t2, bb, bb2}) touched.push_back(v);
        G = bestOpen;
        t1 = t2;  // pending edge t2 -> b2
        t2 = bb2;
      } else {
        applySwap(t2, bb, bb2, bc, bc2);
        added.emplace_back(t1, bb2);
        added.emplace_back(bb, bc2);
        for (int v : {t1, t2, bb, bb2, bc, bc2}) touched.push_back(v);
        G = bestOpen;
        t1 = bc;  // pending edge c -> t2
      }
    }
    for (auto it = log.rbegin(); it != log.rend(); ++it) {
      if (it->ly < 0) reverseSegment(it->p, it->lx);
      else swapAdjacent(it->p, it->ly, it->lx);
    }
    log.clear();
    return false;
  }

  void applyReverse(int i, int len) {
    reverseSegment(i, len);
    log.push_back(Swap{i, len, -1});
  }
  void ensureSums() {
    if (sums_version != tour_version) prefixSums();
  }

  /// Reversing a segment changes every edge inside it, so on an asymmetric
  /// matrix it is not a local move; but near-symmetric instances (path lengths
  /// on a map, like the planner's) need it. With prefix sums of the forward and
  /// backward edge costs along the tour the 2-opt gain is O(1) (as in the
  /// "2h-opt"/reversal evaluation of Johnson & McGeoch's ATSP study); a pass
  /// costs O(nk) plus O(n) per applied move.
  /// Sum over the edges inside tour positions i..j (cyclic) of the forward
  /// minus the backward cost: the change of cost when that segment is reversed.
  double segDiff(int i, int j) const { return i <= j ? S[j] - S[i] : S[n] - S[i] + S[j]; }
  void prefixSums() {
    sums_version = tour_version;
    S.resize(n + 1);
    S[0] = 0.0;
    for (int p = 0; p < n; ++p) {
      const int a = tour[p], b = tour[p + 1 == n ? 0 : p + 1];
      S[p + 1] = S[p] + (D(a, b) - D(b, a));
    }
  }
  void reverseSegment(int i, int len) {
    ++tour_version;
    int pi = i, pj = i + len - 1;
    if (pj >= n) pj -= n;
    for (int x = 0, y = len - 1; x < y; ++x, --y) {
      std::swap(tour[pi], tour[pj]);
      pos[tour[pi]] = pi;
      pos[tour[pj]] = pj;
      if (++pi == n) pi = 0;
      if (--pj < 0) pj = n - 1;
    }
  }
  /// Moves the dirty list into `work`, adding each node's predecessor (each
  /// node once: dirtyFlag marks membership until the list is complete).
  void takeDirty() {
    work.assign(dirty.begin(), dirty.end());
    dirty.clear();
    const std::size_t m = work.size();
    for (std::size_t i = 0; i < m; ++i) {
      const int pv = pred(work[i]);
      if (!dirtyFlag[pv]) {
        dirtyFlag[pv] = 1;
        work.push_back(pv);
      }
    }
    for (int v : work) dirtyFlag[v] = 0;
  }

  /// Or-opt with reversal: a segment S = a2..e of 2 or 3 nodes leaves
  /// a -> S -> e2 and is put back reversed between p and p2 = succ(p):
  /// new edges (a, e2), (p, e), (a2, p2). The new edge p -> e comes from p's
  /// candidates; the gain is O(1) with the prefix sums. Applied as a segment
  /// swap followed by the reversal of S in place.
  /// rem[L-2][q]: gain of taking the L nodes ending at tour position q out of
  /// the tour (closing the gap) and reversing them; p-independent, so one O(n)
  /// sweep serves every insertion point of a pass.
  void removalGains() {
    ensureSums();
    rem[0].resize(n);
    rem[1].resize(n);
    for (int q = 0; q < n; ++q) {
      const int e = tour[q], e2 = tour[q + 1 == n ? 0 : q + 1];
      for (int L = 2; L <= 3; ++L) {
        const int pa2 = wrap(q - (L - 1));
        const int a2 = tour[pa2], a = tour[pa2 == 0 ? n - 1 : pa2 - 1];
        rem[L - 2][q] = D(a, a2) + D(e, e2) - D(a, e2) + segDiff(pa2, q);
      }
    }
    maxRem = -std::numeric_limits<double>::infinity();
    for (int q = 0; q < n; ++q) maxRem = std::max({maxRem, rem[0][q], rem[1][q]});
    if (forward_insertion) {
      remOne.resize(n);
      for (int q = 0; q < n; ++q) {
        const int a = tour[q == 0 ? n - 1 : q - 1], x = tour[q], z = tour[q + 1 == n ? 0 : q + 1];
        remOne[q] = D(a, x) + D(x, z) - D(a, z);
        maxRem = std::max(maxRem, remOne[q]);
      }
    }
    rem_version = tour_version;
  }

  bool reversedInsertionPass() {
    if (n < 5) return false;
    bool any = false;
    const int maxL = n >= 6 ? 3 : 2;  // L + 2 < n
    for (int p : work) {
      if (rem_version != tour_version) removalGains();
      int p2 = succ(p);
      double keep = D(p, p2);
      // g1 = rem + keep - D(p, e) must exceed eps for some candidate e.
      if (maxRem + keep - minOut[p] <= eps) continue;
      const int* cp = &cand[static_cast<std::size_t>(p) * k];
      const double* ccp = &candCost[static_cast<std::size_t>(p) * k];
      for (int r = 0; r < k; ++r) {
        const int e = cp[r];
        const double g0 = keep - ccp[r];
        const int pe = pos[e];
        for (int L = 2; L <= maxL; ++L) {
          const double g1 = rem[L - 2][pe] + g0;
          if (g1 <= eps) continue;
          const int pa2 = wrap(pe - (L - 1));
          const int a2 = tour[pa2];
          if (g1 - D(a2, p2) <= eps) continue;
          // p must lie outside a..e (p == a would be a plain in-place reversal).
          const int a = pred(a2);
          if (wrap(pos[p] - pos[a]) <= L) continue;
          const int e2 = succ(e);
          // Move S after p: window S | e2..p  -> e2..p | S.
          const int ly = wrap(pos[p] - pos[e2]) + 1;
          swapAdjacent(pa2, L, ly);
          reverseSegment(pos[a2], L);
          for (int v : {a, a2, e, e2, p, p2}) push(v);
          any = true;
          removalGains();
          p2 = succ(p);
          keep = D(p, p2);
          break;
        }
        if (forward_insertion && e != p2) {
          // Or-opt of one node: e leaves a -> e -> z and goes between p and
          // p2 (new edges a -> z, p -> e, e -> p2). The chain finds it only
          // when a -> z is among a's candidates; here the removal gain is
          // precomputed, so any candidate e of p is tried in O(1).
          // keep - D(p, e) afresh: a reversed insertion above may have
          // changed p's successor.
          const double g1 = remOne[pos[e]] + keep - ccp[r];
          if (g1 - D(e, p2) > eps) {
            const int a = pred(e), z = succ(e);
            if (a != p) {
              const int ly = wrap(pos[p] - pos[z]) + 1;
              swapAdjacent(pos[e], 1, ly);  // window e | z..p -> z..p | e
              for (int x : {a, e, z, p, p2}) push(x);
              any = true;
              removalGains();
              p2 = succ(p);
              keep = D(p, p2);
            }
          }
        }
      }
    }
    return any;
  }

  void localSearch(int max_depth) {
    do {
      while (q_size > 0) {
        const int a = pop();
        while (improveFrom(a, max_depth)) {
        }
      }
      takeDirty();
    } while (reverse_insertion && reversedInsertionPass());
  }

  double tourCost() const {
    double c = 0.0;
    for (int p = 0; p + 1 < n; ++p) c += D(tour[p], tour[p + 1]);
    return c + D(tour[n - 1], tour[0]);
  }

  /// Reversal-free double bridge inside a window of `window` positions:
  /// S1 S2 S3 (rest) -> S3 S2 S1 (rest) changes 4 edges and cannot be undone
  /// by a single segment swap. Local windows (as LKH's segment kicks) keep the
  /// repair work proportional to the window, not to n.
  void kick(Rng& rng, int window) {
    const int W = std::min(window, n - 1);
    const int L = 3 + rng.below(W - 2);
    int x = 1 + rng.below(L - 1), y = 1 + rng.below(L - 2);
    if (y >= x) ++y;
    if (x > y) std::swap(x, y);
    const int p = rng.below(n);
    const int l1 = x, l2 = y - x, l3 = L - y;
    // S1 S2 S3 -> S3 S2 S1 as two adjacent swaps: (S1)(S2 S3) -> (S2 S3)(S1),
    // then (S2)(S3) -> (S3)(S2).
    for (int v : {at(p + n - 1), at(p), at(p + l1 - 1), at(p + l1), at(p + l1 + l2 - 1),
                  at(p + l1 + l2), at(p + L - 1), at(p + L)})
      push(v);
    swapAdjacent(p, l1, l2 + l3);
    swapAdjacent(p, l2, l3);
  }

  // ---- driver ----------------------------------------------------------------
  /// Closed tour on `costs` (column `zero_column` treated as 0, for open tours;
  /// -1 for none). Fills order (a cycle, any rotation) and stats.
  void solve(const Eigen::MatrixXd& costs, int zero_column, const AtspParams& prm, TourResult& res,
             Clock::time_point t0) {
    const int nn = static_cast<int>(costs.rows());
    if (nn <= std::max(prm.exact_max_n, 3)) {
      heldKarp(costs, zero_column, res.order, hk);
      res.exact = true;
      res.status = TourStatus::Optimal;
      res.time_to_best_s = secondsSince(t0);
      return;
    }
    res.status = TourStatus::Heuristic;
    if (!load(costs, zero_column)) {
      res.order.resize(nn);
      std::iota(res.order.begin(), res.order.end(), 0);
      return;  // every edge forbidden; caller reports Infeasible
    }
    buildCandidates(prm.candidates, prm.inner_candidates, prm.in_candidates);
    forward_insertion = prm.forward_insertion;
    queue.assign(n, 0);
    queued.assign(n, 0);
    q_head = q_size = 0;
    dirtyFlag.assign(n, 0);
    dirty.clear();
    Rng rng(prm.seed);

    construct(nullptr);
    for (int p = 0; p < n; ++p) push(tour[p]);
    localSearch(prm.max_depth);
    double bestCost = tourCost();
    best = tour;
    double runCost = bestCost;  // best of the current run (restart)
    runBest = tour;
    res.time_to_best_s = secondsSince(t0);
    const long long trials =
        prm.max_trials > 0 ? prm.max_trials
                           : std::max<long long>(prm.min_auto_trials,
                                                 static_cast<long long>(prm.trials_per_node) * n);
    // Automatic restart interval: max(50, 2n) for long searches (TSPLIB
    // budgets), but about 8 runs for a small budget, each given at least
    // max(25, n^2/36) stalled trials (measured: 25 at n = 30, where the hard
    // instances' tail of trials-to-best-known shrinks from 257 to ~210 trials at
    // the 97th percentile; at n = 60 and 300 trials an interval of 37-60 lost
    // 8-13 points of hit rate against 120, docs/benchmarks.md).
    const int restartAfter =
        prm.restart_stall_trials > 0
            ? prm.restart_stall_trials
            : static_cast<int>(std::min<long long>(
                  std::max(50, 2 * n),
                  std::max<long long>(std::max(25, n * n / 36), trials / 8)));
    int stall = 0, runStall = 0;
    res.trials = 1;
    for (long long t = 1; t < trials; ++t) {
      if (bestCost <= prm.target_cost) break;
      if (prm.max_stall_trials > 0 && stall >= prm.max_stall_trials) break;
      if (secondsSince(t0) > prm.time_limit_s) { res.status = TourStatus::Timeout; break; }
      if (runStall >= restartAfter) {
        // The run is stuck in a deep basin that local kicks do not leave:
        // start a new run from a randomised greedy tour (LKH's RUNS).
        construct(&rng, prm.restart_noise);
        for (int p = 0; p < n; ++p) push(tour[p]);
        ++res.restarts;
        runStall = 0;
        runCost = std::numeric_limits<double>::infinity();
      } else {
        kick(rng, prm.kick_window);
      }
      localSearch(prm.max_depth);
      const double c = tourCost();
      ++res.trials;
      ++stall;
      if (c < bestCost - eps) {
        bestCost = c;
        best = tour;
        stall = 0;
        ++res.improvements;
        res.time_to_best_s = secondsSince(t0);
      }
      if (c < runCost - eps) {
        runCost = c;
        runBest = tour;
        runStall = 0;
      } else if (c <= runCost + eps) {
        runBest = tour;  // equal cost: move along the plateau
        ++runStall;
      } else {
        setTour(runBest);
        ++runStall;
      }
    }
    if (bestCost <= prm.target_cost && prm.target_is_lower_bound) res.status = TourStatus::Optimal;
    res.order = best;
  }
};

// ---------------------------------------------------------------------------

AtspSolver::AtspSolver(const AtspParams& params) : params_(params), impl_(nullptr) {
  params_.validate();
  impl_ = new Impl();
}
AtspSolver::~AtspSolver() { delete impl_; }
AtspSolver::AtspSolver(AtspSolver&& o) noexcept : params_(o.params_), impl_(o.impl_) {
  o.impl_ = nullptr;
}
AtspSolver& AtspSolver::operator=(AtspSolver&& o) noexcept {
  if (this != &o) {
    delete impl_;
    params_ = o.params_;
    impl_ = o.impl_;
    o.impl_ = nullptr;
  }
  return *this;
}
void AtspSolver::setParams(const AtspParams& params) {
  params.validate();
  params_ = params;
}

TourResult AtspSolver::solveOpenTour(const Eigen::MatrixXd& costs, int start) {
  const auto t0 = Clock::now();
  checkCosts(costs);
  checkStart(start, costs.rows());
  if (!impl_) impl_ = new Impl();
  TourResult res;
  impl_->solve(costs, start, params_, res, t0);
  rotateTo(res.order, start);
  res.cost = openTourCost(costs, res.order);
  if (!std::isfinite(res.cost)) {
    res.status = TourStatus::Infeasible;
    res.cost = std::numeric_limits<double>::infinity();
  }
  res.time_s = secondsSince(t0);
  return res;
}

TourResult AtspSolver::solveClosedTour(const Eigen::MatrixXd& costs) {
  const auto t0 = Clock::now();
  checkCosts(costs);
  TourResult res;
  if (costs.rows() == 0) {
    res.status = TourStatus::Optimal;
    res.cost = 0.0;
    res.exact = true;
    return res;
  }
  if (!impl_) impl_ = new Impl();
  impl_->solve(costs, -1, params_, res, t0);
  rotateTo(res.order, 0);
  res.cost = closedTourCost(costs, res.order);
  if (!std::isfinite(res.cost)) {
    res.status = TourStatus::Infeasible;
    res.cost = std::numeric_limits<double>::infinity();
  }
  res.time_s = secondsSince(t0);
  return res;
}

TourResult AtspSolver::solveOpenTour(const Eigen::MatrixXi& costs, int start) {
  return solveOpenTour(Eigen::MatrixXd(costs.cast<double>()), start);
}
TourResult AtspSolver::solveClosedTour(const Eigen::MatrixXi& costs) {
  return solveClosedTour(Eigen::MatrixXd(costs.cast<double>()));
}

TourResult solveOpenTour(const Eigen::MatrixXd& costs, int start, const AtspParams& params) {
  return AtspSolver(params).solveOpenTour(costs, start);
}
TourResult solveClosedTour(const Eigen::MatrixXd& costs, const AtspParams& params) {
  return AtspSolver(params).solveClosedTour(costs);
}
TourResult solveOpenTour(const Eigen::MatrixXi& costs, int start, const AtspParams& params) {
  return AtspSolver(params).solveOpenTour(costs, start);
}
TourResult solveClosedTour(const Eigen::MatrixXi& costs, const AtspParams& params) {
  return AtspSolver(params).solveClosedTour(costs);
}

namespace {
constexpr int kExactLimit = 20;
void checkExactSize(Eigen::Index n) {
  if (n > kExactLimit) {
    bubble::detail::throwInvalidArgumentMessage("costs has " + std::to_string(n) +
                                                " nodes, the exact solver at most " +
                                                std::to_string(kExactLimit));
  }
}
}  // namespace

TourResult solveClosedTourExact(const Eigen::MatrixXd& costs) {
  checkCosts(costs);
  checkExactSize(costs.rows());
  TourResult r;
  const auto t0 = Clock::now();
  if (costs.rows() == 0) { r.status = TourStatus::Optimal; r.cost = 0.0; r.exact = true; return r; }
  std::vector<double> table;
  heldKarp(costs, -1, r.order, table);
  rotateTo(r.order, 0);
  r.cost = closedTourCost(costs, r.order);
  r.exact = true;
  r.status = std::isfinite(r.cost) ? TourStatus::Optimal : TourStatus::Infeasible;
  r.time_s = secondsSince(t0);
  return r;
}

TourResult solveOpenTourExact(const Eigen::MatrixXd& costs, int start) {
  checkCosts(costs);
  checkStart(start, costs.rows());
  checkExactSize(costs.rows());
  TourResult r;
  const auto t0 = Clock::now();
  std::vector<double> table;
  heldKarp(costs, start, r.order, table);
  rotateTo(r.order, start);
  r.cost = openTourCost(costs, r.order);
  r.exact = true;
  r.status = std::isfinite(r.cost) ? TourStatus::Optimal : TourStatus::Infeasible;
  r.time_s = secondsSince(t0);
  return r;
}

}  // namespace bubble::atsp_s4
