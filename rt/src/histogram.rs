//! A fixed-size log-linear latency histogram (HDR style: every value is kept to within
//! 1/64 of itself, from 1 ns to about 68 s), allocation-free after construction.
//!
//! Why our own and not `hdrhistogram`: this one allocates its fixed bucket array once, at
//! construction, and never again (no resizing, no auto-ranging), so the loop's statistics
//! need no allocation to guard; it is small and tested below.

/// Sub-buckets per power of two.
const SUB: usize = 64;
/// Powers of two covered.
const POW: usize = 36;

/// Latency histogram in nanoseconds.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64]>,
    total: u64,
    max: u64,
    min: u64,
    sum: u128,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn index(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let p = 63 - v.leading_zeros() as usize; // v in [2^p, 2^(p+1))
    let shift = p - 6; // keep 6 significant bits below the leading one
    let sub = ((v >> shift) as usize) - SUB; // 0..64
    (SUB + (p - 6) * SUB + sub).min(SUB * POW - 1)
}

fn lower_bound(i: usize) -> u64 {
    if i < SUB {
        return i as u64;
    }
    let p = (i - SUB) / SUB + 6;
    let sub = (i - SUB) % SUB;
    ((SUB + sub) as u64) << (p - 6)
}

impl Histogram {
    /// An empty histogram (allocates its buckets once).
    pub fn new() -> Self {
        Histogram {
            counts: vec![0; SUB * POW].into_boxed_slice(),
            total: 0,
            max: 0,
            min: u64::MAX,
            sum: 0,
        }
    }

    /// Records one value (ns). Real-time safe.
    pub fn record(&mut self, v: u64) {
        self.counts[index(v)] += 1;
        self.total += 1;
        self.max = self.max.max(v);
        self.min = self.min.min(v);
        self.sum += v as u128;
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.total
    }

    /// No values yet?
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// Largest value.
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Mean value.
    pub fn mean(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.sum as f64 / self.total as f64
        }
    }

    /// The value at quantile q ∈ [0, 1] (upper end of its bucket, never above the max).
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q * self.total as f64).ceil() as u64).clamp(1, self.total);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let upper = if i + 1 < self.counts.len() {
                    lower_bound(i + 1).saturating_sub(1)
                } else {
                    u64::MAX
                };
                return upper.min(self.max).max(lower_bound(i).max(self.min));
            }
        }
        self.max
    }
}

/// The figures a deadline report quotes, in µs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value.
    pub max: f64,
}

impl Histogram {
    /// p50, p99, p99.9 and max in µs.
    pub fn quantiles_us(&self) -> Quantiles {
        let us = |ns: u64| ns as f64 * 1e-3;
        Quantiles {
            p50: us(self.quantile(0.5)),
            p99: us(self.quantile(0.99)),
            p999: us(self.quantile(0.999)),
            max: us(self.max()),
        }
    }
}

impl std::fmt::Display for Quantiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
            self.p50, self.p99, self.p999, self.max
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_one_part_in_64() {
        let mut h = Histogram::new();
        for v in 1..=100_000u64 {
            h.record(v * 1000); // 1 µs .. 100 ms
        }
        for (q, exact) in [
            (0.5, 50_000_000u64),
            (0.99, 99_000_000),
            (0.999, 99_900_000),
        ] {
            let got = h.quantile(q);
            let err = (got as f64 - exact as f64).abs() / exact as f64;
            assert!(err <= 1.0 / 64.0, "q{q}: {got} vs {exact}");
        }
        assert_eq!(h.quantile(1.0), 100_000_000);
        assert_eq!(h.max(), 100_000_000);
        assert_eq!(h.len(), 100_000);
        let mut small = Histogram::new();
        for v in [3, 3, 3, 7] {
            small.record(v);
        }
        assert_eq!((small.quantile(0.5), small.quantile(1.0)), (3, 7));
        assert_eq!(Histogram::new().quantile(0.5), 0);
        assert_eq!(
            small.quantiles_us().to_string(),
            "p50 0.0  p99 0.0  p99.9 0.0  max 0.0"
        );
        let mut ms = Histogram::new();
        ms.record(1_500_000);
        assert_eq!(
            ms.quantiles_us().to_string(),
            "p50 1500.0  p99 1500.0  p99.9 1500.0  max 1500.0"
        );
    }

    #[test]
    fn buckets_are_monotonic() {
        let mut last = 0;
        for v in (0..40)
            .map(|p| 1u64 << p)
            .flat_map(|b| [b, b + b / 3, b + b / 2])
        {
            let i = index(v);
            assert!(i >= last, "{v}");
            assert!(lower_bound(i) <= v, "{v}: {}", lower_bound(i));
            last = i;
        }
    }
}
