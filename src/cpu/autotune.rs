//! Choosing between kernels that compute the same result by timing them.
//!
//! Which kernel is fastest depends on the CPU in ways a vendor or feature check does not
//! capture (AVX-512 on Zen 5 is a clear win, on Ice Lake a smaller one, on an older Xeon a
//! loss; a register blocking fast on one core is slow on the next). So where several kernels
//! compute the same numbers, feature detection only says which *can* run, and [`pick`] times
//! each of those on the real work for a few milliseconds and returns the fastest. Callers
//! cache the [`Choice`] for the process (a `OnceLock`), and keep an environment override
//! that names a candidate and skips the timing.
//!
//! The candidates must compute the same result (bit-identical, or within the tolerance the
//! tests assert): the measurement decides only how fast the answer comes, never what it is.

use std::time::{Duration, Instant};

/// A candidate for [`pick`]: its name and one run of the work it would do.
pub struct Candidate<'a> {
    /// As the override and the benchmarks' output spell it.
    pub name: &'static str,
    /// One run of the work (the real shapes; the result is discarded).
    pub run: Box<dyn FnMut() + 'a>,
}

impl<'a> Candidate<'a> {
    /// A candidate named `name` running `run`.
    pub fn new(name: &'static str, run: impl FnMut() + 'a) -> Candidate<'a> {
        Candidate {
            name,
            run: Box::new(run),
        }
    }
}

/// What [`pick`] chose and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The winner's index among the candidates.
    pub index: usize,
    /// The winner's name.
    pub name: &'static str,
    /// Every candidate's name and its best time for one run, in seconds, in the order given
    /// (empty when an override chose, or when there was only one candidate).
    pub times: Vec<(&'static str, f64)>,
    /// Whether an override named the winner (nothing was timed).
    pub forced: bool,
}

impl Choice {
    /// A choice made without timing (an override, a single candidate).
    pub fn fixed(index: usize, name: &'static str, forced: bool) -> Choice {
        Choice {
            index,
            name,
            times: Vec::new(),
            forced,
        }
    }

    /// `avx2 (avx2 0.210 ms, portable 0.530 ms)`, `avx2 (forced)`, or the name alone.
    pub fn summary(&self) -> String {
        if self.forced {
            return format!("{} (forced)", self.name);
        }
        if self.times.is_empty() {
            return self.name.to_string();
        }
        let t: Vec<String> = self
            .times
            .iter()
            .map(|(n, s)| format!("{n} {:.3} ms", s * 1e3))
            .collect();
        format!("{} ({})", self.name, t.join(", "))
    }

    /// `{"chosen": name, "forced": bool, "ms": {name: ms, …}}` for the benchmarks' JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let ms: serde_json::Map<String, serde_json::Value> = self
            .times
            .iter()
            .map(|(n, s)| (n.to_string(), serde_json::json!(s * 1e3)))
            .collect();
        serde_json::json!({"chosen": self.name, "forced": self.forced, "ms": ms})
    }
}

/// The value of the environment variable `var` when it is set and not empty or `auto`.
pub fn env_override(var: &str) -> Option<String> {
    std::env::var(var)
        .ok()
        .map(|v| v.trim().to_ascii_lowercase())
        .filter(|v| !v.is_empty() && v != "auto")
}

/// The fastest of `candidates`, or the one `forced` names.
///
/// With `forced` naming a candidate, that one wins untimed (`forced` naming none is
/// ignored, as an override for another CPU is). Otherwise each candidate runs once to warm
/// up (caches, lazily built state), then the candidates run in turn, round after round, until
/// every one has had `budget` of running time in total (at least 3 rounds, at most 1000):
/// interleaving the rounds spreads a shared machine's load over all of them. Each one's
/// score is its fastest run (the least disturbed), and the lowest score wins; a tie goes to
/// the earlier candidate, so list them best-guess first.
pub fn pick(candidates: &mut [Candidate<'_>], budget: Duration, forced: Option<&str>) -> Choice {
    assert!(!candidates.is_empty(), "autotune::pick needs a candidate");
    if let Some(f) = forced {
        if let Some(i) = candidates.iter().position(|c| c.name == f) {
            return Choice::fixed(i, candidates[i].name, true);
        }
    }
    if candidates.len() == 1 {
        return Choice::fixed(0, candidates[0].name, false);
    }
    for c in candidates.iter_mut() {
        (c.run)();
    }
    let n = candidates.len();
    let mut best = vec![f64::INFINITY; n];
    let mut spent = vec![0.0f64; n];
    let budget = budget.as_secs_f64();
    for round in 0..1000 {
        if round >= 3 && spent.iter().all(|&s| s >= budget) {
            break;
        }
        for (i, c) in candidates.iter_mut().enumerate() {
            let t = Instant::now();
            (c.run)();
            let s = t.elapsed().as_secs_f64();
            spent[i] += s;
            best[i] = best[i].min(s);
        }
    }
    let mut index = 0;
    for i in 1..n {
        if best[i] < best[index] {
            index = i;
        }
    }
    Choice {
        index,
        name: candidates[index].name,
        times: candidates.iter().map(|c| c.name).zip(best).collect(),
        forced: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    /// Some arithmetic taking about `reps` × a few nanoseconds.
    fn work(reps: u32) -> f32 {
        let mut x = 1.0f32;
        for i in 0..reps {
            x = black_box(x * 1.000_001 + i as f32 * 1e-9);
        }
        x
    }

    #[test]
    fn picks_the_faster_of_two_and_reports_both_times() {
        // "slow" does the same work as "fast" and then four times more: it must lose by
        // ~5×, far outside any scheduling noise, whichever order they are listed in.
        for slow_first in [false, true] {
            let fast = Candidate::new("fast", || {
                black_box(work(20_000));
            });
            let slow = Candidate::new("slow", || {
                black_box(work(20_000));
                black_box(work(80_000));
            });
            let mut c = if slow_first {
                vec![slow, fast]
            } else {
                vec![fast, slow]
            };
            let choice = pick(&mut c, Duration::from_millis(5), None);
            assert_eq!(choice.name, "fast", "{}", choice.summary());
            assert_eq!(choice.index, usize::from(slow_first));
            assert!(!choice.forced);
            assert_eq!(choice.times.len(), 2);
            let t = |n: &str| choice.times.iter().find(|(m, _)| *m == n).unwrap().1;
            assert!(t("slow") > 2.0 * t("fast"), "{}", choice.summary());
            let sum = choice.summary();
            assert!(sum.starts_with("fast (") && sum.contains("slow "), "{sum}");
        }
    }

    #[test]
    fn an_override_wins_untimed_and_an_unknown_one_is_ignored() {
        let runs = std::cell::Cell::new(0u32);
        let mut c = vec![
            Candidate::new("fast", || runs.set(runs.get() + 1)),
            Candidate::new("slow", || {
                runs.set(runs.get() + 1);
                black_box(work(100_000));
            }),
        ];
        let choice = pick(&mut c, Duration::from_millis(1), Some("slow"));
        assert_eq!(
            (choice.index, choice.name, choice.forced),
            (1, "slow", true)
        );
        assert!(choice.times.is_empty());
        assert_eq!(runs.get(), 0, "a forced choice runs nothing");
        assert_eq!(choice.summary(), "slow (forced)");
        let choice = pick(&mut c, Duration::from_millis(1), Some("avx512"));
        assert_eq!((choice.name, choice.forced), ("fast", false));
        assert!(
            runs.get() >= 2 * 4,
            "warm-up and at least 3 timed rounds each"
        );
    }

    #[test]
    fn a_single_candidate_is_not_timed() {
        let mut ran = false;
        let mut c = vec![Candidate::new("only", || ran = true)];
        let choice = pick(&mut c, Duration::from_secs(10), None);
        drop(c);
        assert_eq!(
            (choice.name, choice.forced, choice.times.len()),
            ("only", false, 0)
        );
        assert!(!ran);
    }

    #[test]
    fn env_override_ignores_empty_and_auto() {
        std::env::set_var("RSNET_AUTOTUNE_TEST_VAR", " AVX2 ");
        assert_eq!(
            env_override("RSNET_AUTOTUNE_TEST_VAR").as_deref(),
            Some("avx2")
        );
        std::env::set_var("RSNET_AUTOTUNE_TEST_VAR", "auto");
        assert_eq!(env_override("RSNET_AUTOTUNE_TEST_VAR"), None);
        std::env::remove_var("RSNET_AUTOTUNE_TEST_VAR");
        assert_eq!(env_override("RSNET_AUTOTUNE_TEST_VAR"), None);
    }
}
