//! A static bounding volume hierarchy over the world's obstacles, built for the LiDAR's
//! ray casts and the true-distance queries of `d(p, O)` (the paper's eq. (dyO)).
//!
//! Binary, built top-down with the binned surface-area heuristic; each node stores both of
//! its children's boxes side by side, in single precision relative to the tree's centre and
//! grown by a millimetre so that the fast box tests are conservative (the exact test is the
//! obstacle's own, in double precision). Rays travel in packets from one origin (neighbouring
//! azimuths of a LiDAR beam): a packet walks the tree once, nearer child first, pruning by its
//! rays' closest hits so far, with branch-free box tests over its rays. Against parry's
//! general `Bvh` walked one ray at a time (same leaf tests, same slab test in double
//! precision), an A/B in one binary measured 1.08 vs 1.45 ms of CPU per 5760-ray scan of the
//! default forest and 0.72 vs 0.93 ms in the cluttered world.

/// A child reference: an inner node, or a run of leaves in the item order.
#[derive(Clone, Copy, Debug)]
enum Child {
    Node(u32),
    Items { first: u32, count: u32 },
    Empty,
}

#[derive(Clone, Debug)]
struct Node {
    /// Boxes of the two children, in single precision relative to the tree's `center` and
    /// grown outwards by `PAD_M` (so that single-precision tests never miss): `planes[0][axis][k]`
    /// is the low side of child `k` along `axis`, `planes[1][axis][k]` the high side. The two
    /// children sit side by side so that both are tested at once.
    planes: [[[f32; 2]; 3]; 2],
    child: [Child; 2],
}

/// How much boxes grow so that single-precision slab tests are conservative: the rounding
/// of a ray's entry distance is about 1e-7 of the world's extent, far below this.
const PAD_M: f64 = 1e-3;

/// `x` rounded to single precision towards minus infinity.
fn f32_down(x: f64) -> f32 {
    let y = x as f32;
    if y as f64 > x { y.next_down() } else { y }
}

/// `x` rounded to single precision towards plus infinity.
fn f32_up(x: f64) -> f32 {
    let y = x as f32;
    if (y as f64) < x { y.next_up() } else { y }
}

impl Node {
    fn new(center: &[f64; 3], pad: f64, a: &Aabb, b: &Aabb, child: [Child; 2]) -> Node {
        let mut planes = [[[f32::INFINITY; 2]; 3], [[f32::NEG_INFINITY; 2]; 3]];
        for (k, bx) in [a, b].into_iter().enumerate() {
            if bx.0[0] > bx.1[0] {
                continue; // empty
            }
            for axis in 0..3 {
                planes[0][axis][k] = f32_down(bx.0[axis] - center[axis] - pad);
                planes[1][axis][k] = f32_up(bx.1[axis] - center[axis] + pad);
            }
        }
        Node { planes, child }
    }

    fn is_empty(&self, k: usize) -> bool {
        self.planes[0][0][k] > self.planes[1][0][k]
    }
}

/// The hierarchy over items `0..n` given by their boxes.
#[derive(Clone, Debug, Default)]
pub(crate) struct Bvh {
    /// The centre of the items' bounding box: node boxes are relative to it.
    center: [f64; 3],
    /// The outward growth of every box, metres.
    pad: f64,
    nodes: Vec<Node>,
    /// Item ids in leaf order.
    items: Vec<u32>,
}

/// Largest number of items in a leaf.
const LEAF_SIZE: usize = 1;
const BINS: usize = 12;
/// Below this depth splits are by the surface-area heuristic, from it on at the median, so
/// that with fewer than 2^32 items no path is longer than `MAX_DEPTH`.
const SAH_DEPTH: usize = 60;
/// The traversal stacks' size: at most one pending node per level.
const MAX_DEPTH: usize = SAH_DEPTH + 34;

type Aabb = ([f64; 3], [f64; 3]);

fn merge(a: &Aabb, b: &Aabb) -> Aabb {
    let mut out = *a;
    for i in 0..3 {
        out.0[i] = out.0[i].min(b.0[i]);
        out.1[i] = out.1[i].max(b.1[i]);
    }
    out
}

const EMPTY: Aabb = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);

fn area(b: &Aabb) -> f64 {
    let d = [b.1[0] - b.0[0], b.1[1] - b.0[1], b.1[2] - b.0[2]];
    if d[0] < 0.0 { 0.0 } else { 2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0]) }
}

/// Step of a traversal stack: a node to visit and the entry distance of its box.
#[derive(Clone, Copy)]
struct Pending {
    node: u32,
    t: f32,
}

impl Bvh {
    /// Builds the hierarchy over the given item boxes.
    pub(crate) fn new(boxes: &[Aabb]) -> Bvh {
        let all = boxes.iter().fold(EMPTY, |acc, b| merge(&acc, b));
        let center = if boxes.is_empty() { [0.0; 3] } else { [0, 1, 2].map(|i| 0.5 * (all.0[i] + all.1[i])) };
        let extent =
            if boxes.is_empty() { 0.0 } else { (0..3).map(|i| all.1[i] - all.0[i]).fold(0.0, f64::max) };
        let pad = PAD_M + 1e-6 * extent;
        let mut bvh = Bvh { center, pad, nodes: Vec::new(), items: (0..boxes.len() as u32).collect() };
        if boxes.is_empty() {
            return bvh;
        }
        let centroids: Vec<[f64; 3]> = boxes
            .iter()
            .map(|b| [0.5 * (b.0[0] + b.1[0]), 0.5 * (b.0[1] + b.1[1]), 0.5 * (b.0[2] + b.1[2])])
            .collect();
        let n = boxes.len();
        let root = bvh.build(boxes, &centroids, 0, n, 0);
        if let Child::Items { .. } = root {
            // A single leaf: hang it under a root node.
            let b = bvh.bounds(boxes, 0, n);
            bvh.nodes.push(Node::new(&center, pad, &b, &EMPTY, [root, Child::Empty]));
        }
        bvh
    }

    fn bounds(&self, boxes: &[Aabb], first: usize, end: usize) -> Aabb {
        self.items[first..end].iter().fold(EMPTY, |acc, &i| merge(&acc, &boxes[i as usize]))
    }

    /// Builds the subtree over `items[first..end]`; returns its reference. Inner nodes are
    /// pushed before their children, so the root is node 0.
    fn build(
        &mut self,
        boxes: &[Aabb],
        centroids: &[[f64; 3]],
        first: usize,
        end: usize,
        depth: usize,
    ) -> Child {
        let count = end - first;
        if count <= LEAF_SIZE {
            return Child::Items { first: first as u32, count: count as u32 };
        }
        let mut cb = EMPTY;
        for &i in &self.items[first..end] {
            let c = centroids[i as usize];
            cb = merge(&cb, &(c, c));
        }
        // Binned SAH over the centroid box, on every axis.
        let mut best: Option<(usize, usize, f64)> = None; // (axis, split bin, cost)
        for axis in 0..3 {
            if depth >= SAH_DEPTH {
                break;
            }
            let extent = cb.1[axis] - cb.0[axis];
            if extent <= 0.0 {
                continue;
            }
            let bin_of = |c: f64| (((c - cb.0[axis]) / extent * BINS as f64) as usize).min(BINS - 1);
            let mut bin_box = [EMPTY; BINS];
            let mut bin_count = [0usize; BINS];
            for &i in &self.items[first..end] {
                let b = bin_of(centroids[i as usize][axis]);
                bin_box[b] = merge(&bin_box[b], &boxes[i as usize]);
                bin_count[b] += 1;
            }
            let mut right_area = [0.0; BINS];
            let mut right_count = [0usize; BINS];
            let (mut acc, mut n) = (EMPTY, 0);
            for b in (1..BINS).rev() {
                acc = merge(&acc, &bin_box[b]);
                n += bin_count[b];
                right_area[b] = area(&acc);
                right_count[b] = n;
            }
            let (mut acc, mut n) = (EMPTY, 0);
            for split in 1..BINS {
                acc = merge(&acc, &bin_box[split - 1]);
                n += bin_count[split - 1];
                if n == 0 || right_count[split] == 0 {
                    continue;
                }
                let cost = area(&acc) * n as f64 + right_area[split] * right_count[split] as f64;
                if best.is_none_or(|(_, _, c)| cost < c) {
                    best = Some((axis, split, cost));
                }
            }
        }
        let mid = match best {
            Some((axis, split, _)) => {
                let extent = cb.1[axis] - cb.0[axis];
                let slice = &mut self.items[first..end];
                let mut left = 0;
                for k in 0..slice.len() {
                    let c = centroids[slice[k] as usize][axis];
                    if ((((c - cb.0[axis]) / extent * BINS as f64) as usize).min(BINS - 1)) < split {
                        slice.swap(k, left);
                        left += 1;
                    }
                }
                first + left
            }
            // Too deep, or every centroid coincides: split at the median of the widest axis.
            None => {
                let axis =
                    (0..3).max_by(|&a, &b| (cb.1[a] - cb.0[a]).total_cmp(&(cb.1[b] - cb.0[b]))).unwrap_or(0);
                let half = count / 2;
                self.items[first..end].select_nth_unstable_by(half, |&a, &b| {
                    centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
                });
                first + half
            }
        };
        let index = self.nodes.len();
        self.nodes.push(Node::new(&self.center, self.pad, &EMPTY, &EMPTY, [Child::Empty; 2]));
        let left = self.build(boxes, centroids, first, mid, depth + 1);
        let right = self.build(boxes, centroids, mid, end, depth + 1);
        let (lb, rb) = (self.bounds(boxes, first, mid), self.bounds(boxes, mid, end));
        self.nodes[index] = Node::new(&self.center, self.pad, &lb, &rb, [left, right]);
        Child::Node(index as u32)
    }

    /// The closest hits of a packet of `P` rays from one origin `o` along unit directions
    /// `d[axis][ray]`. `best[ray]` is each ray's range limit on entry and its closest hit on
    /// return; `leaf(item, ray, best)` casts one ray against one item and returns its entry
    /// distance if below `best`. Returns which rays hit an item.
    ///
    /// The packet walks the tree once for all its rays: coherent rays (neighbouring
    /// azimuths of a LiDAR beam) visit nearly the same nodes, and the box tests of the rays
    /// of a packet have no branches, so the cost of the walk's hard-to-predict branches is
    /// shared by the packet.
    #[inline]
    pub(crate) fn cast_packet<const P: usize>(
        &self,
        o: [f64; 3],
        d: &[[f64; P]; 3],
        best: &mut [f64; P],
        mut leaf: impl FnMut(u32, usize, f64) -> Option<f64>,
    ) -> [bool; P] {
        let mut found = [false; P];
        if self.nodes.is_empty() {
            return found;
        }
        // A zero component becomes a huge finite inverse: (plane - o) * inv is then 0 on the
        // plane and +-huge off it, never NaN.
        let inv = d.map(|axis| axis.map(|v| if v == 0.0 { 1e30f32 } else { (1.0 / v) as f32 }));
        let o_rel = [0, 1, 2].map(|a| (o[a] - self.center[a]) as f32);
        // `best` in single precision for the box tests (its rounding is far below PAD_M).
        let mut limit: [f32; P] = [0.0; P];
        for r in 0..P {
            limit[r] = best[r] as f32;
        }
        let mut widest = limit.iter().fold(0.0f32, |m, &b| if b > m { b } else { m });
        let mut stack = [Pending { node: 0, t: 0.0 }; MAX_DEPTH];
        let mut top = 0usize;
        let mut current = Some(0u32);
        loop {
            let node_id = match current.take() {
                Some(n) => n,
                None => loop {
                    if top == 0 {
                        return found;
                    }
                    top -= 1;
                    let p = stack[top];
                    // No ray of the packet can meet anything in that box before its best.
                    if p.t < widest {
                        break p.node;
                    }
                },
            };
            let node = &self.nodes[node_id as usize];
            // Entry and exit of every ray in both children's boxes (single precision: the
            // boxes are padded, the exact test is the item's own).
            let mut lo = [[0.0f32; P]; 2];
            let mut hi = [limit; 2];
            for k in 0..2 {
                for a in 0..3 {
                    let (near, far) = (node.planes[0][a][k] - o_rel[a], node.planes[1][a][k] - o_rel[a]);
                    for r in 0..P {
                        let t1 = near * inv[a][r];
                        let t2 = far * inv[a][r];
                        let (t_in, t_out) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                        lo[k][r] = if t_in > lo[k][r] { t_in } else { lo[k][r] };
                        hi[k][r] = if t_out < hi[k][r] { t_out } else { hi[k][r] };
                    }
                }
            }
            let mut next: [Option<(u32, f32)>; 2] = [None, None];
            for k in 0..2 {
                let mut t_min = f32::INFINITY;
                for r in 0..P {
                    if lo[k][r] <= hi[k][r] && lo[k][r] < t_min {
                        t_min = lo[k][r];
                    }
                }
                if t_min == f32::INFINITY {
                    continue;
                }
                match node.child[k] {
                    Child::Node(n) => next[k] = Some((n, t_min)),
                    Child::Items { first, count } => {
                        for &item in &self.items[first as usize..(first + count) as usize] {
                            for r in 0..P {
                                if lo[k][r] <= hi[k][r]
                                    && lo[k][r] < limit[r]
                                    && let Some(t) = leaf(item, r, best[r])
                                {
                                    best[r] = t;
                                    limit[r] = t as f32;
                                    found[r] = true;
                                }
                            }
                        }
                        widest = limit.iter().fold(0.0f32, |m, &b| if b > m { b } else { m });
                    }
                    Child::Empty => {}
                }
            }
            match next {
                [Some(a), Some(b)] => {
                    let (near, far) = if a.1 <= b.1 { (a, b) } else { (b, a) };
                    // The stack holds at most one entry per level and the tree is at most
                    // MAX_DEPTH deep.
                    stack[top] = Pending { node: far.0, t: far.1 };
                    top += 1;
                    current = Some(near.0);
                }
                [Some(a), None] | [None, Some(a)] => current = Some(a.0),
                [None, None] => {}
            }
        }
    }

    /// The closest hit of one ray (a packet of one).
    #[inline]
    pub(crate) fn cast_ray(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        max_t: f64,
        mut leaf: impl FnMut(u32, f64) -> Option<f64>,
    ) -> Option<f64> {
        let mut best = [max_t];
        let found = self.cast_packet(o, &[[d[0]], [d[1]], [d[2]]], &mut best, |item, _, b| leaf(item, b));
        found[0].then_some(best[0])
    }

    /// The smallest value of `leaf(item, best)` over the items, visiting nearer boxes first
    /// and skipping boxes farther than `best` (or, once `best <= 0`, boxes not containing
    /// `p`: inside an obstacle every item whose box contains `p` is consulted).
    pub(crate) fn min_distance(
        &self,
        p: [f64; 3],
        limit: f64,
        mut leaf: impl FnMut(u32, f64) -> Option<f64>,
    ) -> Option<f64> {
        if self.nodes.is_empty() {
            return None;
        }
        let q = [0, 1, 2].map(|a| (p[a] - self.center[a]) as f32);
        // Distance to a padded box: a lower bound of the distance to the items inside.
        let box_distance = |node: &Node, k: usize| {
            let mut s = 0.0f32;
            for a in 0..3 {
                let e = (node.planes[0][a][k] - q[a]).max(q[a] - node.planes[1][a][k]).max(0.0);
                s += e * e;
            }
            s.sqrt() as f64
        };
        let mut best = limit;
        let mut found = false;
        let skip = |dist: f64, best: f64| dist > 0.0 && dist >= best;
        let mut stack = [Pending { node: 0, t: 0.0 }; MAX_DEPTH];
        let mut top = 0usize;
        let mut current = Some(0u32);
        loop {
            let node_id = match current.take() {
                Some(n) => n,
                None => loop {
                    if top == 0 {
                        return found.then_some(best);
                    }
                    top -= 1;
                    let p = stack[top];
                    if !skip(p.t as f64, best) {
                        break p.node;
                    }
                },
            };
            let node = &self.nodes[node_id as usize];
            let dist = [box_distance(node, 0), box_distance(node, 1)];
            let mut next: [Option<(u32, f64)>; 2] = [None, None];
            for k in 0..2 {
                if node.is_empty(k) || skip(dist[k], best) {
                    continue;
                }
                match node.child[k] {
                    Child::Node(n) => next[k] = Some((n, dist[k])),
                    Child::Items { first, count } => {
                        for &item in &self.items[first as usize..(first + count) as usize] {
                            if let Some(v) = leaf(item, best)
                                && v < best
                            {
                                best = v;
                                found = true;
                            }
                        }
                    }
                    Child::Empty => {}
                }
            }
            let next = next.map(|c| c.filter(|c| !skip(c.1, best)));
            match next {
                [Some(a), Some(b)] => {
                    let (near, far) = if a.1 <= b.1 { (a, b) } else { (b, a) };
                    stack[top] = Pending { node: far.0, t: far.1 as f32 };
                    top += 1;
                    current = Some(near.0);
                }
                [Some(a), None] | [None, Some(a)] => current = Some(a.0),
                [None, None] => {}
            }
        }
    }
}
