//! The fuzz targets on the stable toolchain: every target's body run on its committed corpus
//! (`fuzz/corpus/<target>/`, which also keeps the inputs of fixed crashes), on the
//! repository's own files that are its seeds, and on a fixed number of seeded random mutations
//! of them. This is what `tools/fuzz.sh` runs when nightly is missing; it is not coverage-guided
//! fuzzing, only a replay that keeps finding what the corpus and simple mutations reach.
//!
//! `DLOGRASP_FUZZ_MUTATIONS` (default 300) mutations per target, `DLOGRASP_FUZZ_SEED` (default
//! 1) the random seed.

use std::path::{Path, PathBuf};

use dlograsp_fuzz::TARGETS;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The repository's own files that seed `target` besides its corpus.
fn repository_seeds(target: &str) -> Vec<PathBuf> {
    let repo = root().join("..");
    match target {
        "method_config" => vec![
            repo.join("configs/default.toml"),
            repo.join("configs/thesis.toml"),
        ],
        "graph_toml" => vec![repo.join("tests/golden/run/graph.toml")],
        "recording" => vec![repo.join("tests/golden/run/recording.mcap")],
        _ => vec![],
    }
}

fn inputs(target: &str) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("corpus").join(target))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.sort();
    files.extend(repository_seeds(target));
    files
        .iter()
        .map(|p| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect()
}

/// xorshift64*: a fixed, dependency-free sequence.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const INTERESTING: &[&[u8]] = &[
    &[0],
    &[0xff],
    &[0x7f],
    &[0x80],
    &[0xff, 0xff, 0xff, 0xff],
    &[0, 0, 0, 0x80],
    &[0, 0, 0, 0, 0, 0, 0xf0, 0x7f], // f64 infinity
    &[1, 0, 0, 0, 0, 0, 0xf8, 0x7f], // f64 NaN
    b"nan",
    b"-1",
    b"1e309",
    b"18446744073709551615",
    b"\"",
    b"[",
    b"{",
    b"\n",
];

/// A few byte-level mutations of `input`, or of another input spliced in.
fn mutate(rng: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(v.len() + 1);
        match rng.below(6) {
            0 if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] = rng.next() as u8;
            }
            2 => {
                let end = (at + 1 + rng.below(16)).min(v.len());
                v.drain(at.min(end)..end);
            }
            3 => {
                let bytes = INTERESTING[rng.below(INTERESTING.len())];
                v.splice(at..at, bytes.iter().copied());
            }
            4 if !other.is_empty() => {
                let from = rng.below(other.len());
                let to = (from + 1 + rng.below(64)).min(other.len());
                v.splice(at..at, other[from..to].iter().copied());
            }
            _ => v.truncate(at),
        }
    }
    v
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn replay(target: &str) {
    let (_, body) = TARGETS
        .iter()
        .find(|(name, _)| *name == target)
        .expect("a known target");
    let mut corpus = inputs(target);
    for input in &corpus {
        body(input);
    }
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let mut rng = Rng(env_u64("DLOGRASP_FUZZ_SEED", 1) | 1);
    let mutations = env_u64("DLOGRASP_FUZZ_MUTATIONS", 300);
    for i in 0..mutations {
        let input = &corpus[rng.below(corpus.len())];
        let other = &corpus[rng.below(corpus.len())];
        let mut mutated = mutate(&mut rng, input, other);
        if input.is_empty() {
            mutated.extend((0..rng.below(256)).map(|_| rng.next() as u8));
        }
        let outcome = std::panic::catch_unwind(|| body(&mutated));
        if outcome.is_err() {
            let dir = std::env::temp_dir().join(format!("dlograsp-fuzz-crash-{target}"));
            std::fs::create_dir_all(&dir).ok();
            let path = dir.join(format!("mutation-{i}"));
            std::fs::write(&path, &mutated).ok();
            panic!(
                "{target}: mutation {i} panicked; input saved as {}",
                path.display()
            );
        }
    }
}

macro_rules! targets {
    ($($t:ident),+) => {$(
        #[test]
        fn $t() {
            replay(stringify!($t));
        }
    )+};
}

targets!(
    capture_json,
    capture_images,
    spline_json,
    method_config,
    graph_toml,
    model_manifest,
    recording,
    shm_payload,
    ros_messages
);

#[test]
fn every_target_is_replayed() {
    assert_eq!(TARGETS.len(), 9, "add the new target to `targets!`");
}

#[test]
#[ignore = "writes fuzz/corpus/*/seed-*; run by hand when a format changes"]
fn write_seeds() {
    for (target, name, bytes) in dlograsp_fuzz::seeds::all() {
        let dir = root().join("corpus").join(target);
        std::fs::create_dir_all(&dir).expect("corpus folder");
        std::fs::write(dir.join(name), bytes).expect("seed");
    }
}
