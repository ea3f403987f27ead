//! Field-by-field reading of JSON values, so that every error names the file and the exact field
//! (serde's own type errors give only a line and column).

use std::path::Path;

use serde_json::{Map, Value};

use crate::CaptureError;

/// A JSON object being read, with the path of the file and of the object inside it.
pub(crate) struct Obj<'a> {
    pub file: &'a Path,
    pub at: String,
    pub map: &'a Map<String, Value>,
}

fn join(at: &str, key: &str) -> String {
    if at.is_empty() {
        key.to_owned()
    } else {
        format!("{at}.{key}")
    }
}

impl<'a> Obj<'a> {
    pub fn root(file: &'a Path, value: &'a Value) -> Result<Self, CaptureError> {
        let map = value
            .as_object()
            .ok_or_else(|| CaptureError::field(file, "<root>", "must be a JSON object"))?;
        Ok(Self {
            file,
            at: String::new(),
            map,
        })
    }

    pub fn err(&self, key: &str, reason: impl Into<String>) -> CaptureError {
        CaptureError::field(self.file, join(&self.at, key), reason)
    }

    pub fn get(&self, key: &str) -> Option<&'a Value> {
        self.map.get(key).filter(|v| !v.is_null())
    }

    pub fn required(&self, key: &str) -> Result<&'a Value, CaptureError> {
        self.get(key).ok_or_else(|| self.err(key, "is missing"))
    }

    pub fn object(&self, key: &str) -> Result<Obj<'a>, CaptureError> {
        let map = self
            .required(key)?
            .as_object()
            .ok_or_else(|| self.err(key, "must be an object"))?;
        Ok(Obj {
            file: self.file,
            at: join(&self.at, key),
            map,
        })
    }

    pub fn f64(&self, key: &str) -> Result<f64, CaptureError> {
        let v = self.required(key)?;
        v.as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.err(key, format!("must be a finite number, is {v}")))
    }

    pub fn usize(&self, key: &str) -> Result<usize, CaptureError> {
        let v = self.required(key)?;
        v.as_u64()
            .and_then(|x| usize::try_from(x).ok())
            .ok_or_else(|| self.err(key, format!("must be a whole number >= 0, is {v}")))
    }

    pub fn string(&self, key: &str) -> Result<Option<&'a str>, CaptureError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_str()
                .map(Some)
                .ok_or_else(|| self.err(key, format!("must be a string, is {v}"))),
        }
    }

    pub fn f64_array<const N: usize>(&self, key: &str) -> Result<[f64; N], CaptureError> {
        let v = self.required(key)?;
        let arr = v
            .as_array()
            .filter(|a| a.len() == N)
            .ok_or_else(|| self.err(key, format!("must be an array of {N} numbers, is {v}")))?;
        let mut out = [0.0; N];
        for (i, (o, x)) in out.iter_mut().zip(arr).enumerate() {
            *o = x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                self.err(
                    &format!("{key}[{i}]"),
                    format!("must be a finite number, is {x}"),
                )
            })?;
        }
        Ok(out)
    }

    pub fn array(&self, key: &str) -> Result<Vec<Obj<'a>>, CaptureError> {
        let arr = self
            .required(key)?
            .as_array()
            .ok_or_else(|| self.err(key, "must be an array"))?;
        arr.iter()
            .enumerate()
            .map(|(i, v)| {
                let at = format!("{}[{i}]", join(&self.at, key));
                let map = v.as_object().ok_or_else(|| {
                    CaptureError::field(self.file, at.clone(), "must be an object")
                })?;
                Ok(Obj {
                    file: self.file,
                    at,
                    map,
                })
            })
            .collect()
    }
}
