//! ONNX Runtime: loading its library, building sessions with the manifest's execution providers
//! and threads, and checking each model's signature against the export it claims to be.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::ep;
use ort::session::Session;
use ort::value::{TensorElementType, ValueType};

use super::manifest::{Provider, RuntimeSection};

/// The environment variable `ort` reads the library from.
pub const ORT_DYLIB_PATH: &str = "ORT_DYLIB_PATH";

/// ONNX Runtime could not be loaded or a model could not be opened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RuntimeError {
    /// No ONNX Runtime library was found.
    #[error("ONNX Runtime library not found (looked for {looked}): run tools/setup-onnx.sh, or set ORT_DYLIB_PATH or [runtime] library to a libonnxruntime.so (1.22 or newer)")]
    NoLibrary {
        /// Where it looked.
        looked: String,
    },
    /// The library could not be loaded or initialised.
    #[error("{library}: cannot load ONNX Runtime: {reason}")]
    Load {
        /// The library.
        library: PathBuf,
        /// ort's reason.
        reason: String,
    },
    /// The process already loaded another library (one per process).
    #[error("ONNX Runtime is already loaded from {loaded}, not {wanted}: one library per process")]
    OtherLibrary {
        /// The loaded one.
        loaded: PathBuf,
        /// The one asked for.
        wanted: PathBuf,
    },
    /// A listed execution provider cannot be registered (never silently replaced by the CPU).
    #[error("{model}: execution provider `{provider}` cannot be registered: {reason} (list only providers this ONNX Runtime has; the CPU wheel has only `cpu`)")]
    Provider {
        /// The model file.
        model: PathBuf,
        /// The provider.
        provider: &'static str,
        /// ONNX Runtime's reason.
        reason: String,
    },
    /// The model file is missing, corrupt or not loadable.
    #[error("{model}: cannot load the model: {reason}")]
    Model {
        /// The model file.
        model: PathBuf,
        /// Why.
        reason: String,
    },
    /// The model's inputs or outputs are not those of the export it should be.
    #[error("{model}: not {export}: {reason}")]
    Signature {
        /// The model file.
        model: PathBuf,
        /// The export it should be.
        export: &'static str,
        /// The tensor and both shapes or types.
        reason: String,
    },
}

/// The project's default library: `.cache/onnxruntime/libonnxruntime.so` of the source tree.
pub fn default_library() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(".cache/onnxruntime/libonnxruntime.so")
}

/// Which library `runtime` asks for: `[runtime] library` if given, else `ORT_DYLIB_PATH` if
/// set, else [`default_library`]. A library named explicitly must exist: it is never replaced
/// by another one.
pub fn library_for(runtime: &RuntimeSection) -> Result<PathBuf, RuntimeError> {
    find_library(
        runtime.library.as_deref(),
        std::env::var_os(ORT_DYLIB_PATH).map(PathBuf::from),
        default_library(),
    )
}

/// [`library_for`]'s rule on given places.
pub fn find_library(
    configured: Option<&Path>,
    from_env: Option<PathBuf>,
    default: PathBuf,
) -> Result<PathBuf, RuntimeError> {
    let (origin, path) = match (configured, from_env) {
        (Some(p), _) => ("[runtime] library", p.to_owned()),
        (None, Some(p)) => (ORT_DYLIB_PATH, p),
        (None, None) => ("the project's cache", default),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(RuntimeError::NoLibrary {
            looked: format!("{origin} {}", path.display()),
        })
    }
}

static ENVIRONMENT: OnceLock<Mutex<Option<(PathBuf, Environment)>>> = OnceLock::new();

/// The process's ONNX Runtime environment, loading `library` the first time.
pub fn environment(library: &Path) -> Result<Environment, RuntimeError> {
    let cell = ENVIRONMENT.get_or_init(|| Mutex::new(None));
    let mut slot = cell.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((loaded, env)) = &*slot {
        if loaded != library {
            return Err(RuntimeError::OtherLibrary {
                loaded: loaded.clone(),
                wanted: library.to_owned(),
            });
        }
        return Ok(env.clone());
    }
    let load = |reason: String| RuntimeError::Load {
        library: library.to_owned(),
        reason,
    };
    let env = ort::init_from(library)
        .map_err(|e| load(e.to_string()))?
        .with_name("dlograsp")
        .with_telemetry(false)
        .build()
        .map_err(|e| load(e.to_string()))?;
    *slot = Some((library.to_owned(), env.clone()));
    Ok(env)
}

/// Opens `model` with `runtime`'s providers (each must register) and a fixed thread count:
/// `intra_threads` in the operator pool, one inter-op thread, sequential execution, so that
/// results do not depend on scheduling.
pub fn session(
    env: &Environment,
    runtime: &RuntimeSection,
    model: &Path,
) -> Result<Session, RuntimeError> {
    let fail = |reason: String| RuntimeError::Model {
        model: model.to_owned(),
        reason,
    };
    if !model.is_file() {
        return Err(fail("no such file".into()));
    }
    let mut builder = Session::builder(env).map_err(|e| fail(e.to_string()))?;
    builder = builder
        .with_intra_threads(runtime.intra_threads)
        .map_err(|e| fail(e.to_string()))?;
    builder = builder
        .with_inter_threads(1)
        .map_err(|e| fail(e.to_string()))?;
    builder = builder
        .with_parallel_execution(false)
        .map_err(|e| fail(e.to_string()))?;
    for &provider in &runtime.execution_providers {
        let dispatch = match provider {
            Provider::Cpu => ep::CPU::default().build(),
            Provider::Cuda => ep::CUDA::default().build(),
            Provider::Tensorrt => ep::TensorRT::default().build(),
        }
        .error_on_failure();
        builder =
            builder
                .with_execution_providers([dispatch])
                .map_err(|e| RuntimeError::Provider {
                    model: model.to_owned(),
                    provider: provider.name(),
                    reason: e.to_string(),
                })?;
    }
    builder
        .commit_from_file(model)
        .map_err(|e| fail(e.to_string()))
}

/// The element type of a tensor in a signature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Elem {
    /// `float32`.
    F32,
    /// `int64`.
    I64,
    /// `bool`.
    Bool,
}

impl Elem {
    fn of(t: TensorElementType) -> Option<Elem> {
        match t {
            TensorElementType::Float32 => Some(Elem::F32),
            TensorElementType::Int64 => Some(Elem::I64),
            TensorElementType::Bool => Some(Elem::Bool),
            _ => None,
        }
    }
}

/// A dimension of a tensor in a signature: fixed by the export, or free (a dynamic axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// The export has this size (a model may also leave it dynamic).
    Is(i64),
    /// Any size.
    Any,
}

/// One tensor of a signature.
#[derive(Debug, Clone, Copy)]
pub struct TensorSpec {
    /// Its name in the export.
    pub name: &'static str,
    /// Its element type.
    pub elem: Elem,
    /// Its dimensions.
    pub dims: &'static [Dim],
}

/// The inputs and outputs of an export.
#[derive(Debug, Clone, Copy)]
pub struct Signature {
    /// The export, for errors ("Depth Anything V2 (fabio-sim/Depth-Anything-ONNX)").
    pub export: &'static str,
    /// Every input, none more.
    pub inputs: &'static [TensorSpec],
    /// The outputs read (the model may have more).
    pub outputs: &'static [TensorSpec],
}

/// The dimensions a model declares for a tensor (−1 where dynamic).
pub type Dims = Vec<i64>;

/// What a checked model declares: each spec's dimensions, in the signature's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Declared {
    /// The inputs'.
    pub inputs: Vec<Dims>,
    /// The outputs'.
    pub outputs: Vec<Dims>,
}

fn shape_text(dims: &[i64]) -> String {
    let d: Vec<String> = dims
        .iter()
        .map(|&d| if d < 0 { "?".into() } else { d.to_string() })
        .collect();
    format!("[{}]", d.join(", "))
}

fn spec_text(dims: &[Dim]) -> String {
    let d: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Is(n) => n.to_string(),
            Dim::Any => "?".into(),
        })
        .collect();
    format!("[{}]", d.join(", "))
}

/// Checks `session`'s inputs and outputs against `sig`: every input of the signature and no
/// other, every output it reads, each with its element type, rank and fixed sizes.
pub fn check(session: &Session, sig: &Signature, model: &Path) -> Result<Declared, RuntimeError> {
    let err = |reason: String| RuntimeError::Signature {
        model: model.to_owned(),
        export: sig.export,
        reason,
    };
    let declared = |list: &[ort::value::Outlet], spec: &TensorSpec, what: &str| {
        let Some(outlet) = list.iter().find(|o| o.name() == spec.name) else {
            let names: Vec<&str> = list.iter().map(|o| o.name()).collect();
            return Err(err(format!(
                "no {what} `{}` (it has {})",
                spec.name,
                names.join(", ")
            )));
        };
        let ValueType::Tensor { ty, shape, .. } = outlet.dtype() else {
            return Err(err(format!("{what} `{}` is not a tensor", spec.name)));
        };
        if Elem::of(*ty) != Some(spec.elem) {
            return Err(err(format!(
                "{what} `{}` is {ty}, the export has {:?}",
                spec.name, spec.elem
            )));
        }
        let dims: Vec<i64> = shape.iter().copied().collect();
        let fits = dims.len() == spec.dims.len()
            && dims.iter().zip(spec.dims).all(|(&d, s)| match s {
                Dim::Is(n) => d < 0 || d == *n,
                Dim::Any => true,
            });
        if !fits {
            return Err(err(format!(
                "{what} `{}` has shape {}, the export has {}",
                spec.name,
                shape_text(&dims),
                spec_text(spec.dims)
            )));
        }
        Ok(dims)
    };
    let inputs = sig
        .inputs
        .iter()
        .map(|s| declared(session.inputs(), s, "input"))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(extra) = session
        .inputs()
        .iter()
        .find(|o| !sig.inputs.iter().any(|s| s.name == o.name()))
    {
        return Err(err(format!("unexpected input `{}`", extra.name())));
    }
    let outputs = sig
        .outputs
        .iter()
        .map(|s| declared(session.outputs(), s, "output"))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Declared { inputs, outputs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explicit_library_is_never_replaced_by_another() {
        let dir = tempfile::tempdir().unwrap();
        let lib = dir.path().join("libonnxruntime.so");
        std::fs::write(&lib, b"").unwrap();
        let missing = dir.path().join("missing.so");
        assert_eq!(
            find_library(Some(&lib), None, missing.clone()).unwrap(),
            lib
        );
        assert_eq!(
            find_library(None, Some(lib.clone()), missing.clone()).unwrap(),
            lib
        );
        assert_eq!(find_library(None, None, lib.clone()).unwrap(), lib);
        let e = find_library(Some(&missing), Some(lib.clone()), lib.clone()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("ONNX Runtime library not found (looked for [runtime] library {}): run tools/setup-onnx.sh, or set ORT_DYLIB_PATH or [runtime] library to a libonnxruntime.so (1.22 or newer)", missing.display())
        );
        let e = find_library(None, Some(missing.clone()), lib).unwrap_err();
        assert!(e.to_string().contains("ORT_DYLIB_PATH "), "{e}");
    }
}
