//! A Monte Carlo study in shards: the K-th of N deterministic slices of one draw (each run
//! depends on the seed and its index alone), each written with a `shard.json` beside its
//! outputs, and the merge of the N shards into exactly what one unsharded run writes. The
//! shards are separate processes, on one machine or a cluster's (a Slurm job array, say); the
//! merge checks that they are one study, complete.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::app::montecarlo::{McRun, Region, SensorKind};
use crate::scenario::Scenario;

/// The name of a shard's description in its output folder.
pub const SHARD_FILE: &str = "shard.json";

/// Which slice: shard `k` of `n` (1 ≤ k ≤ n).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, from 1.
    pub k: usize,
    /// The number of shards.
    pub n: usize,
}

/// A bad `--shard`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--shard '{text}': {cause}")]
pub struct ShardError {
    /// The argument as given.
    pub text: String,
    /// Why it is refused.
    pub cause: String,
}

impl Shard {
    /// Parses `K/N` (1 ≤ K ≤ N ≤ `runs`).
    pub fn parse(text: &str, runs: usize) -> Result<Shard, ShardError> {
        let err = |cause: &str| ShardError {
            text: text.to_string(),
            cause: cause.to_string(),
        };
        let (k, n) = text
            .split_once('/')
            .ok_or_else(|| err("expected K/N, e.g. 3/10"))?;
        let (k, n): (usize, usize) = match (k.trim().parse(), n.trim().parse()) {
            (Ok(k), Ok(n)) => (k, n),
            _ => return Err(err("K and N must be whole numbers")),
        };
        if n == 0 || k == 0 || k > n {
            return Err(err("needs 1 ≤ K ≤ N"));
        }
        if n > runs {
            return Err(err("N must not exceed --runs (a shard without runs)"));
        }
        Ok(Shard { k, n })
    }

    /// The run indices of this shard among `runs`: a contiguous slice, ⌊(k−1) runs/n⌋ up to
    /// ⌊k runs/n⌋, so that the shards in order are the runs in order.
    pub fn indices(&self, runs: usize) -> Range<usize> {
        (self.k - 1) * runs / self.n..self.k * runs / self.n
    }
}

/// What makes shards one study: the scenario (by name and by a fingerprint of its settings),
/// the number of runs, the seed and the region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Study {
    /// The scenario's name.
    pub scenario: String,
    /// A hash of every setting of the scenario that a run uses (not where it was read from).
    pub fingerprint: String,
    /// Runs of the whole study.
    pub runs: usize,
    /// Seed of the draw.
    pub seed: u64,
    /// Region of the starts.
    pub region: Region,
    /// What measures the runs.
    pub sensor: SensorKind,
}

impl Study {
    /// The study of `runs` starts of `scenario` from `seed` in `region`.
    pub fn new(
        scenario: &Scenario,
        runs: usize,
        seed: u64,
        region: Region,
        sensor: SensorKind,
    ) -> Study {
        Study {
            scenario: scenario.name.clone(),
            fingerprint: fingerprint(scenario),
            runs,
            seed,
            region,
            sensor,
        }
    }
}

/// FNV-1a (64 bit) of the scenario's settings as `Debug` prints them, where it was read from
/// left out (the same file at another path on another machine is the same study).
pub fn fingerprint(scenario: &Scenario) -> String {
    let mut s = scenario.clone();
    s.source_name.clear();
    let text = format!("{s:?}");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// `shard.json`: the study, which shard, and its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardFile {
    /// The study the shard belongs to.
    pub study: Study,
    /// Which shard.
    pub shard: Shard,
    /// Its runs, in index order.
    pub results: Vec<McRun>,
}

/// Why shards cannot be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A shard folder has no readable `shard.json`.
    #[error("{path}: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        cause: String,
    },
    /// A shard of another study.
    #[error("{path}: not the study of {first} ({what} differs)")]
    OtherStudy {
        /// The shard's file.
        path: PathBuf,
        /// The first shard's file.
        first: PathBuf,
        /// Which property differs.
        what: &'static str,
    },
    /// The same shard twice.
    #[error("shard {k}/{n} is given twice: {a} and {b}")]
    Twice {
        /// The shard.
        k: usize,
        /// Of.
        n: usize,
        /// One folder.
        a: PathBuf,
        /// The other.
        b: PathBuf,
    },
    /// Shards missing.
    #[error("shards missing: {missing:?} of {n} (given: {given})")]
    Missing {
        /// The missing shard numbers.
        missing: Vec<usize>,
        /// Of.
        n: usize,
        /// How many were given.
        given: usize,
    },
    /// A shard number outside 1..=N, or N outside 1..=runs.
    #[error("{path}: shard {k}/{n} of {runs} runs is not a shard (needs 1 ≤ K ≤ N ≤ runs)")]
    BadShard {
        /// The shard's file.
        path: PathBuf,
        /// The shard.
        k: usize,
        /// Of.
        n: usize,
        /// Runs of the study.
        runs: usize,
    },
    /// A shard whose runs are not its slice.
    #[error("{path}: its runs are not those of shard {k}/{n} (indices {from}..{to})")]
    WrongRuns {
        /// The shard's file.
        path: PathBuf,
        /// The shard.
        k: usize,
        /// Of.
        n: usize,
        /// Its slice.
        from: usize,
        /// Its slice's end.
        to: usize,
    },
}

/// Reads `dir/shard.json`.
pub fn read_shard(dir: &Path) -> Result<ShardFile, MergeError> {
    let path = dir.join(SHARD_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| MergeError::Read {
        path: path.clone(),
        cause: format!(
            "cannot read it ({e}): is this the output folder of `homing montecarlo --shard K/N`?"
        ),
    })?;
    serde_json::from_str(&text).map_err(|e| MergeError::Read {
        path,
        cause: format!("not a shard description: {e}"),
    })
}

/// The study and all its runs in index order from its shards (each given once, all present,
/// of one study, each holding exactly its slice), read from the folders `dirs`.
pub fn merge(dirs: &[PathBuf]) -> Result<(Study, Vec<McRun>), MergeError> {
    let mut shards: Vec<(PathBuf, ShardFile)> = Vec::with_capacity(dirs.len());
    for d in dirs {
        shards.push((d.join(SHARD_FILE), read_shard(d)?));
    }
    let Some((first_path, first)) = shards.first().cloned() else {
        return Err(MergeError::Missing {
            missing: vec![],
            n: 0,
            given: 0,
        });
    };
    for (path, s) in &shards {
        let Shard { k, n } = s.shard;
        if k == 0 || k > n || n > s.study.runs {
            return Err(MergeError::BadShard {
                path: path.clone(),
                k,
                n,
                runs: s.study.runs,
            });
        }
    }
    let n = first.shard.n;
    let mut slots: Vec<Option<(PathBuf, ShardFile)>> = vec![None; n];
    for (path, s) in shards {
        let study = &s.study;
        let what = if study.scenario != first.study.scenario {
            Some("the scenario")
        } else if study.sensor != first.study.sensor {
            Some("the sensor")
        } else if study.fingerprint != first.study.fingerprint {
            Some("the scenario's settings")
        } else if study.runs != first.study.runs {
            Some("the number of runs")
        } else if study.seed != first.study.seed {
            Some("the seed")
        } else if study.region != first.study.region {
            Some("the region")
        } else if s.shard.n != n {
            Some("the number of shards")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(MergeError::OtherStudy {
                path,
                first: first_path,
                what,
            });
        }
        let range = s.shard.indices(study.runs);
        let indices: Vec<usize> = s.results.iter().map(|r| r.index).collect();
        if indices != range.clone().collect::<Vec<_>>() {
            return Err(MergeError::WrongRuns {
                path,
                k: s.shard.k,
                n,
                from: range.start,
                to: range.end,
            });
        }
        let slot = &mut slots[s.shard.k - 1];
        if let Some((a, _)) = slot {
            return Err(MergeError::Twice {
                k: s.shard.k,
                n,
                a: a.clone(),
                b: path,
            });
        }
        *slot = Some((path, s));
    }
    let missing: Vec<usize> = (1..=n).filter(|k| slots[k - 1].is_none()).collect();
    if !missing.is_empty() {
        return Err(MergeError::Missing {
            missing,
            n,
            given: dirs.len(),
        });
    }
    let runs = slots
        .into_iter()
        .flatten()
        .flat_map(|(_, s)| s.results)
        .collect();
    Ok((first.study, runs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_runs_once_in_order() {
        for (runs, n) in [(10, 3), (7, 7), (2000, 16), (5, 1)] {
            let mut all = Vec::new();
            for k in 1..=n {
                all.extend(Shard { k, n }.indices(runs));
            }
            assert_eq!(all, (0..runs).collect::<Vec<_>>(), "{runs} in {n}");
        }
    }

    #[test]
    fn shard_parsing_and_checks() {
        assert_eq!(Shard::parse("3/10", 100).unwrap(), Shard { k: 3, n: 10 });
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", "2/200"] {
            assert!(Shard::parse(bad, 100).is_err(), "{bad}");
        }
        let e = Shard::parse("2/200", 100).unwrap_err().to_string();
        assert!(e.contains("--shard '2/200'") && e.contains("--runs"), "{e}");
    }

    #[test]
    fn the_fingerprint_is_of_the_settings_not_the_path() {
        let a = Scenario::preset("thesis-i").unwrap();
        let mut b = a.clone();
        b.source_name = "/elsewhere/thesis-i.toml".into();
        assert_eq!(fingerprint(&a), fingerprint(&b));
        b.noise.sigma = 0.01;
        assert_ne!(fingerprint(&a), fingerprint(&b));
    }
}
