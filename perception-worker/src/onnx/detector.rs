//! Grounding DINO, as X-AnyLabeling's `export_grounding_dino_onnx.py` exports it: `img`
//! [1, 3, H, W], `input_ids` i64 [1, L], `attention_mask` bool [1, L], `position_ids` i64
//! [1, L], `token_type_ids` i64 [1, L], `text_token_mask` bool [1, L, L] → `logits` [1, Q, 256]
//! (before the sigmoid) and `boxes` [1, Q, 4] (normalised cx, cy, w, h).
//!
//! As the export's reference code: the caption lowercased and ending in "."; BERT WordPiece
//! tokens; the sub-sentence masks and position ids from the special tokens (`[CLS]`, `[SEP]`, ".",
//! "?"); at most 256 tokens; the image resized straight (bilinear) to the export's size,
//! ImageNet-normalised; the sigmoid of the logits; a query whose best token score exceeds the
//! box threshold is a detection, its phrase the prompt's tokens scoring above the text
//! threshold. A detection with no prompt word in its phrase is not of the prompt and is dropped.
//! The best remaining detection is the DLO.

use std::path::Path;
use std::time::Instant;

use ort::session::Session;
use ort::value::TensorRef;
use tokenizers::Tokenizer;

use super::image::{Filter, ImageResize};
use super::runtime::{self, Dim, Elem, Signature, TensorSpec};
use super::{ModelError, StageTimes};

/// The export's signature.
pub const SIGNATURE: Signature = Signature {
    export: "Grounding DINO (X-AnyLabeling export_grounding_dino_onnx.py)",
    inputs: &[
        TensorSpec {
            name: "img",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(3), Dim::Any, Dim::Any],
        },
        TensorSpec {
            name: "input_ids",
            elem: Elem::I64,
            dims: &[Dim::Is(1), Dim::Any],
        },
        TensorSpec {
            name: "attention_mask",
            elem: Elem::Bool,
            dims: &[Dim::Is(1), Dim::Any],
        },
        TensorSpec {
            name: "position_ids",
            elem: Elem::I64,
            dims: &[Dim::Is(1), Dim::Any],
        },
        TensorSpec {
            name: "token_type_ids",
            elem: Elem::I64,
            dims: &[Dim::Is(1), Dim::Any],
        },
        TensorSpec {
            name: "text_token_mask",
            elem: Elem::Bool,
            dims: &[Dim::Is(1), Dim::Any, Dim::Any],
        },
    ],
    outputs: &[
        TensorSpec {
            name: "logits",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any, Dim::Is(MAX_TEXT_LEN as i64)],
        },
        TensorSpec {
            name: "boxes",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any, Dim::Is(4)],
        },
    ],
};

/// The text length of the model (`max_text_len`).
pub const MAX_TEXT_LEN: usize = 256;

/// The caption as the model reads it: lowercased, trimmed, ending in ".".
pub fn caption(prompt: &str) -> String {
    let mut c = prompt.to_lowercase().trim().to_owned();
    if !c.ends_with('.') {
        c.push('.');
    }
    c
}

/// A tokenised caption with the masks the export expects.
#[derive(Debug, Clone, PartialEq)]
pub struct TokenisedPrompt {
    /// The caption.
    pub caption: String,
    /// Token ids.
    pub input_ids: Vec<i64>,
    /// All set (one caption, no padding).
    pub attention_mask: Vec<bool>,
    /// Position ids restarting after each special token.
    pub position_ids: Vec<i64>,
    /// Token type ids.
    pub token_type_ids: Vec<i64>,
    /// `L × L`, row-major: tokens attend within their sub-sentence; specials to themselves.
    pub text_token_mask: Vec<bool>,
    /// Whether each token is a word of the prompt (not a special token).
    pub is_word: Vec<bool>,
}

impl TokenisedPrompt {
    /// The number of tokens.
    pub fn len(&self) -> usize {
        self.input_ids.len()
    }

    /// Whether there are no tokens.
    pub fn is_empty(&self) -> bool {
        self.input_ids.is_empty()
    }
}

/// The sub-sentence masks and position ids of the export's reference code
/// (`generate_masks_with_special_tokens_and_transfer_map`) for tokens whose special ones are
/// flagged in `special`: each run of tokens after a special token up to and including the next
/// attends within itself and counts positions from 0; the first and last tokens attend only to
/// themselves, at position 0.
pub fn sub_sentence_masks(special: &[bool]) -> (Vec<bool>, Vec<i64>) {
    let n = special.len();
    let mut mask = vec![false; n * n];
    for i in 0..n {
        mask[i * n + i] = true;
    }
    let mut position = vec![0i64; n];
    let mut previous = 0usize;
    for col in (0..n).filter(|&c| special[c]) {
        if col != 0 && col != n - 1 {
            for r in previous + 1..=col {
                for c in previous + 1..=col {
                    mask[r * n + c] = true;
                }
                position[r] = (r - previous - 1) as i64;
            }
        }
        previous = col;
    }
    (mask, position)
}

/// The detector could not be set up with a tokenizer or prompt.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PromptError {
    /// The tokenizer file could not be read.
    #[error("{path}: cannot read the tokenizer: {reason}")]
    Tokenizer {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The tokenizer lacks a token the model needs.
    #[error(
        "{path}: the tokenizer has no `{token}` token (is it bert-base-uncased's tokenizer.json?)"
    )]
    MissingToken {
        /// The file.
        path: String,
        /// The token.
        token: &'static str,
    },
    /// The prompt has no word the tokenizer knows.
    #[error("the prompt {prompt:?} tokenises to nothing (no word but special and unknown tokens): give the DLO's name, e.g. \"white bent string.\"")]
    Empty {
        /// The prompt.
        prompt: String,
    },
    /// Tokenising failed.
    #[error("cannot tokenise the prompt {prompt:?}: {reason}")]
    Encode {
        /// The prompt.
        prompt: String,
        /// Why.
        reason: String,
    },
}

/// A BERT WordPiece tokenizer with the special tokens the masks need.
pub struct PromptTokenizer {
    tokenizer: Tokenizer,
    specials: Vec<u32>,
    unknown: Option<u32>,
}

impl PromptTokenizer {
    /// Reads `path` (`tokenizer.json`).
    pub fn read(path: &Path) -> Result<PromptTokenizer, PromptError> {
        let shown = path.display().to_string();
        if !path.is_file() {
            return Err(PromptError::Tokenizer {
                path: shown,
                reason: "no such file".into(),
            });
        }
        let tokenizer = Tokenizer::from_file(path).map_err(|e| PromptError::Tokenizer {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
        let mut specials = Vec::new();
        for token in ["[CLS]", "[SEP]"] {
            specials.push(
                tokenizer
                    .token_to_id(token)
                    .ok_or(PromptError::MissingToken {
                        path: shown.clone(),
                        token,
                    })?,
            );
        }
        specials.extend([".", "?"].iter().filter_map(|t| tokenizer.token_to_id(t)));
        let unknown = tokenizer.token_to_id("[UNK]");
        Ok(PromptTokenizer {
            tokenizer,
            specials,
            unknown,
        })
    }

    /// Tokenises `prompt` as the model reads it, truncated to [`MAX_TEXT_LEN`].
    pub fn tokenise(&self, prompt: &str) -> Result<TokenisedPrompt, PromptError> {
        let caption = caption(prompt);
        let enc =
            self.tokenizer
                .encode(caption.as_str(), true)
                .map_err(|e| PromptError::Encode {
                    prompt: prompt.to_owned(),
                    reason: e.to_string(),
                })?;
        let n = enc.get_ids().len().min(MAX_TEXT_LEN);
        let ids = &enc.get_ids()[..n];
        let special: Vec<bool> = ids.iter().map(|id| self.specials.contains(id)).collect();
        let is_word: Vec<bool> = special.iter().map(|s| !s).collect();
        if !ids
            .iter()
            .zip(&is_word)
            .any(|(id, &w)| w && Some(*id) != self.unknown)
        {
            return Err(PromptError::Empty {
                prompt: prompt.to_owned(),
            });
        }
        let (text_token_mask, position_ids) = sub_sentence_masks(&special);
        Ok(TokenisedPrompt {
            caption,
            input_ids: ids.iter().map(|&i| i as i64).collect(),
            attention_mask: enc.get_attention_mask()[..n]
                .iter()
                .map(|&m| m != 0)
                .collect(),
            position_ids,
            token_type_ids: enc.get_type_ids()[..n].iter().map(|&t| t as i64).collect(),
            text_token_mask,
            is_word,
        })
    }

    /// The words of `ids` (a detection's phrase).
    pub fn decode(&self, ids: &[u32]) -> String {
        self.tokenizer.decode(ids, true).unwrap_or_default()
    }
}

/// A detection of the prompt, in camera pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// `[x1, y1, x2, y2]`, clamped to the image.
    pub box_px: [f32; 4],
    /// The query's best token score (after the sigmoid).
    pub score: f32,
    /// The prompt's words that the query matched.
    pub phrase: String,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The thresholds and the choice among queries, on the raw outputs (`logits` `Q × T`,
/// `boxes` `Q × 4`) for a prompt of `prompt.len()` tokens and an image of `w` × `h`.
/// Returns the best query's index with its detection, or `None` when no query passes both
/// thresholds.
pub fn select(
    logits: &[f32],
    boxes: &[f32],
    queries: usize,
    text_len: usize,
    prompt: &TokenisedPrompt,
    thresholds: (f32, f32),
    (w, h): (usize, usize),
) -> Option<(usize, [f32; 4], f32, Vec<usize>)> {
    let (box_threshold, text_threshold) = thresholds;
    let mut best: Option<(usize, f32, Vec<usize>)> = None;
    for q in 0..queries {
        let row = &logits[q * text_len..(q + 1) * text_len];
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let score = sigmoid(max);
        if score <= box_threshold || best.as_ref().is_some_and(|b| b.1 >= score) {
            continue;
        }
        // The phrase: prompt words above the text threshold ([CLS] at 0 and the last column
        // excluded, as the reference does).
        let words: Vec<usize> = (1..prompt.len().min(text_len - 1))
            .filter(|&j| prompt.is_word[j] && sigmoid(row[j]) > text_threshold)
            .collect();
        if !words.is_empty() {
            best = Some((q, score, words));
        }
    }
    let (q, score, words) = best?;
    let b = &boxes[q * 4..q * 4 + 4];
    let (wf, hf) = (w as f32, h as f32);
    let (cx, cy, bw, bh) = (b[0] * wf, b[1] * hf, b[2] * wf, b[3] * hf);
    let box_px = [
        (cx - bw / 2.0).clamp(0.0, wf),
        (cy - bh / 2.0).clamp(0.0, hf),
        (cx + bw / 2.0).clamp(0.0, wf),
        (cy + bh / 2.0).clamp(0.0, hf),
    ];
    Some((q, box_px, score, words))
}

/// A loaded Grounding DINO with its tokenizer and prompt.
pub struct Detector {
    session: Session,
    tokenizer: PromptTokenizer,
    prompt: TokenisedPrompt,
    size: (usize, usize),
    thresholds: (f32, f32),
    resize: Option<ImageResize>,
    input: Vec<f32>,
    name: String,
}

impl Detector {
    /// Wraps a session of `file`, checking its signature; `size` (width, height) is used where
    /// the export's image dimensions are dynamic.
    pub fn new(
        session: Session,
        file: &Path,
        tokenizer: PromptTokenizer,
        prompt: &str,
        size: (usize, usize),
        thresholds: (f32, f32),
    ) -> Result<Detector, super::OnnxError> {
        let declared = runtime::check(&session, &SIGNATURE, file)?;
        let img = &declared.inputs[0];
        let size = (
            if img[3] > 0 { img[3] as usize } else { size.0 },
            if img[2] > 0 { img[2] as usize } else { size.1 },
        );
        let prompt = tokenizer.tokenise(prompt)?;
        Ok(Detector {
            session,
            tokenizer,
            prompt,
            size,
            thresholds,
            resize: None,
            input: Vec::new(),
            name: file.display().to_string(),
        })
    }

    /// The prompt as tokenised.
    pub fn prompt(&self) -> &TokenisedPrompt {
        &self.prompt
    }

    /// The size (width, height) the image is resized to.
    pub fn input_size(&self) -> (usize, usize) {
        self.size
    }

    /// The best detection of the prompt in `rgb` (`w` × `h`), or `None`.
    pub fn run(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        times: &mut StageTimes,
    ) -> Result<Option<Detection>, ModelError> {
        let t0 = Instant::now();
        if self.resize.as_ref().map(|r| (r.src(), r.dst())) != Some(((w, h), self.size)) {
            self.resize = Some(ImageResize::new((w, h), self.size, Filter::Linear));
        }
        let resize = self.resize.as_mut().ok_or(ModelError::Internal("resize"))?;
        resize.run(rgb, &mut self.input);
        let p = &self.prompt;
        let l = p.len();
        let run_err = |e: ort::Error| ModelError::run(&self.name, e);
        let img =
            TensorRef::from_array_view(([1usize, 3, self.size.1, self.size.0], &self.input[..]))
                .map_err(run_err)?;
        let ids = TensorRef::from_array_view(([1usize, l], &p.input_ids[..])).map_err(run_err)?;
        let att =
            TensorRef::from_array_view(([1usize, l], &p.attention_mask[..])).map_err(run_err)?;
        let pos =
            TensorRef::from_array_view(([1usize, l], &p.position_ids[..])).map_err(run_err)?;
        let tt =
            TensorRef::from_array_view(([1usize, l], &p.token_type_ids[..])).map_err(run_err)?;
        let ttm = TensorRef::from_array_view(([1usize, l, l], &p.text_token_mask[..]))
            .map_err(run_err)?;
        let t1 = Instant::now();
        let outputs = self
            .session
            .run(ort::inputs![
                "img" => img,
                "input_ids" => ids,
                "attention_mask" => att,
                "position_ids" => pos,
                "token_type_ids" => tt,
                "text_token_mask" => ttm,
            ])
            .map_err(|e| ModelError::run(&self.name, e))?;
        let t2 = Instant::now();
        let (ls, logits) = outputs["logits"]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::run(&self.name, e))?;
        let (bs, boxes) = outputs["boxes"]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::run(&self.name, e))?;
        let (ls, bs): (Vec<i64>, Vec<i64>) =
            (ls.iter().copied().collect(), bs.iter().copied().collect());
        let (queries, text_len) = match (&ls[..], &bs[..]) {
            ([1, q, t], [1, qb, 4]) if q == qb && *t >= 2 => (*q as usize, *t as usize),
            _ => {
                return Err(ModelError::OutputShape {
                    model: self.name.clone(),
                    tensor: "logits/boxes",
                    shape: [ls, bs].concat(),
                    expected: "[1, Q, T] and [1, Q, 4]",
                })
            }
        };
        for (tensor, values) in [("logits", logits), ("boxes", boxes)] {
            if values.iter().any(|v| !v.is_finite()) {
                return Err(ModelError::NotFinite {
                    model: self.name.clone(),
                    tensor,
                });
            }
        }
        let found = select(logits, boxes, queries, text_len, p, self.thresholds, (w, h));
        let detection = found.map(|(_, box_px, score, words)| {
            let ids: Vec<u32> = words.iter().map(|&j| p.input_ids[j] as u32).collect();
            Detection {
                box_px,
                score,
                phrase: self.tokenizer.decode(&ids),
            }
        });
        times.add(t1 - t0, t2 - t1, t2.elapsed());
        Ok(detection)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_caption_is_lowercased_and_ends_with_a_full_stop() {
        assert_eq!(caption("  White Bent String "), "white bent string.");
        assert_eq!(caption("a tube."), "a tube.");
        assert_eq!(caption(""), ".");
    }

    #[test]
    fn the_masks_match_the_exports_own_example() {
        // export_onnx's example: "the running dog ." -> [CLS] the running dog . [SEP]
        let special = [true, false, false, false, true, true];
        let (mask, position) = sub_sentence_masks(&special);
        assert_eq!(position, [0, 0, 1, 2, 3, 0]);
        let rows: Vec<Vec<bool>> = mask.chunks(6).map(<[bool]>::to_vec).collect();
        let t = true;
        let f = false;
        assert_eq!(
            rows,
            [
                [t, f, f, f, f, f],
                [f, t, t, t, t, f],
                [f, t, t, t, t, f],
                [f, t, t, t, t, f],
                [f, t, t, t, t, f],
                [f, f, f, f, f, t],
            ]
        );
    }

    #[test]
    fn two_phrases_get_two_sub_sentences() {
        // [CLS] a b . c . [SEP]
        let special = [true, false, false, true, false, true, true];
        let (mask, position) = sub_sentence_masks(&special);
        assert_eq!(position, [0, 0, 1, 2, 0, 1, 0]);
        assert!(mask[7 + 3] && !mask[7 + 4], "a attends to '.', not to c");
        assert!(mask[4 * 7 + 5] && !mask[4 * 7 + 3]);
    }

    fn prompt(words: usize) -> TokenisedPrompt {
        let n = words + 3;
        let mut special = vec![false; n];
        special[0] = true;
        special[n - 2] = true;
        special[n - 1] = true;
        let (text_token_mask, position_ids) = sub_sentence_masks(&special);
        TokenisedPrompt {
            caption: String::new(),
            input_ids: (0..n as i64).collect(),
            attention_mask: vec![true; n],
            position_ids,
            token_type_ids: vec![0; n],
            text_token_mask,
            is_word: special.iter().map(|s| !s).collect(),
        }
    }

    #[test]
    fn the_best_query_with_a_prompt_word_wins_and_its_box_is_in_pixels() {
        let p = prompt(2); // [CLS] w w . [SEP]
        let t = 8;
        let mut logits = vec![-10.0f32; 3 * t];
        logits[0] = 6.0; // query 0: only [CLS] -> no phrase
        logits[t + 1] = 1.0; // query 1: word 1 at 0.73
        logits[2 * t + 2] = 2.0; // query 2: word 2 at 0.88 -> best
        let boxes = [0.2, 0.2, 0.1, 0.1, 0.5, 0.5, 0.2, 0.2, 0.25, 0.5, 0.5, 0.25];
        let (q, b, score, words) =
            select(&logits, &boxes, 3, t, &p, (0.35, 0.25), (640, 480)).unwrap();
        assert_eq!((q, words), (2, vec![2]));
        assert!((score - sigmoid(2.0)).abs() < 1e-6);
        assert_eq!(b, [0.0, 180.0, 320.0, 300.0]);
        // above both thresholds only when they allow it
        assert!(select(&logits, &boxes, 3, t, &p, (0.9, 0.25), (640, 480)).is_none());
        let (q, ..) = select(&logits, &boxes, 3, t, &p, (0.35, 0.8), (640, 480)).unwrap();
        assert_eq!(q, 2);
        assert!(select(&logits, &boxes, 3, t, &p, (0.35, 0.9), (640, 480)).is_none());
    }
}
