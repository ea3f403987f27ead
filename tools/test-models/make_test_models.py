#!/usr/bin/env python3
"""Writes the project's stand-in models for the perception-worker's ONNX backend.

Each model has exactly the input and output signature of the export the manifest names, and
computes a known function of its input, so that the Rust pre- and post-processing (resize
conventions, normalisation, prompt coordinates, mask upsampling, thresholds) is checked
against known answers rather than against "something came out":

* ``depth_static.onnx`` / ``depth_dynamic.onnx`` -- Depth Anything V2 as fabio-sim/Depth-Anything-ONNX
  exports it: ``image`` f32 [1,3,518,518] (static) or [1,3,H,W] (dynamic) -> ``depth`` [1,H,W].
  depth = relu(n_R + 0.5 n_G + 0.25 n_B + 3), n_c the ImageNet-normalised channel: affine in the
  pixel values, so a linear image stays linear through any resize that preserves linear
  functions, and a swapped channel or a wrong mean/std changes the answer.
* ``groundingdino.onnx`` -- Grounding DINO as X-AnyLabeling's export_grounding_dino_onnx.py exports it:
  ``img`` [1,3,H,W], ``input_ids`` i64 [1,L], ``attention_mask`` bool [1,L], ``position_ids`` i64
  [1,L], ``token_type_ids`` i64 [1,L], ``text_token_mask`` bool [1,L,L] -> ``logits`` [1,900,256],
  ``boxes`` [1,900,4] (normalised cx, cy, w, h). Query 0's box is the exact bounding box of the
  bright pixels (mean normalised channel > 1) and its logits are +4 on word tokens (id >= 10 in
  the stand-in vocabulary, attention mask set), -4 on special tokens, -10 past L (and -10
  everywhere when no pixel is bright). Query 1 is a
  decoy: a higher score (+6) but only on the [CLS] position, so a detector that ignores the text
  threshold picks its wrong box [0.2, 0.2, 0.1, 0.1]. Every other query scores -10.
* ``sam2_encoder.onnx`` / ``sam2_decoder.onnx`` -- SAM 2 as vietanhdev/samexporter exports it.
  The encoder passes the mean normalised channel, average-pooled to 256/128/64, as its three
  features. The decoder's mask 1 is "bright AND inside the box of points 0 and 1" (in the 1024
  frame, labels 2 and 3 required; otherwise all negative), mask 0 its negation, mask 2 all
  negative; predicted IoUs [0.2, 0.9, 0.5], so only a decoder that picks the best IoU finds it.
* ``tokenizer.json`` -- a small BERT-style WordPiece tokenizer (lower-casing BERT normaliser,
  BERT pre-tokeniser, [CLS] $A [SEP]) in the `tokenizers` format, with a vocabulary of a few words
  and every letter as a piece, so that any lower-case word tokenises without [UNK].
* ``models.toml`` (the manifest of the above), ``models-dynamic.toml`` (dynamic depth),
  ``depth_wrong_signature.onnx`` (input 512 x 512), ``depth_nan.onnx`` (NaN out) and ``corrupt.onnx`` (not a model).

Usage: make_test_models.py OUT_DIR
"""

import json
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = [helper.make_opsetid("", 18)]
IR_VERSION = 8
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
# "Bright" in the stand-ins: the mean ImageNet-normalised channel above this (about 185/255 grey).
BRIGHT = 1.0
# Stand-in vocabulary: ids below this are special tokens or punctuation.
FIRST_WORD_ID = 10


def const(name, array):
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(np.asarray(array), name))


def save(graph, path):
    model = helper.make_model(graph, opset_imports=OPSET, producer_name="dlograsp-test-models")
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model)
    onnx.save(model, path)


def depth_model(path, height, width, input_side=None, nan=False):
    h = input_side if input_side else height
    w = input_side if input_side else width
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, h, w])
    depth = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, h, w])
    nodes = [
        const("weights", np.array([1.0, 0.5, 0.25], dtype=np.float32).reshape(1, 3, 1, 1)),
        const("axes1", np.array([1], dtype=np.int64)),
        const("offset", np.array(3.0, dtype=np.float32)),
        helper.make_node("Mul", ["image", "weights"], ["weighted"]),
        helper.make_node("ReduceSum", ["weighted", "axes1"], ["summed"], keepdims=0),
        helper.make_node("Add", ["summed", "offset"], ["shifted"]),
        helper.make_node("Relu", ["shifted"], ["relu"] if nan else ["depth"]),
    ]
    if nan:  # sqrt of a negative number: NaN everywhere
        nodes += [helper.make_node("Neg", ["relu"], ["negative"]),
                  const("minus_one", np.array(-1.0, dtype=np.float32)),
                  helper.make_node("Add", ["negative", "minus_one"], ["below_zero"]),
                  helper.make_node("Sqrt", ["below_zero"], ["depth"])]
    save(helper.make_graph(nodes, "depth_anything_v2_standin", [image], [depth]), path)


def bright_nodes(source, out):
    """Mean normalised channel of `source` [1,3,H,W] -> `out` [1,1,H,W]."""
    return [
        const(out + "_axes", np.array([1], dtype=np.int64)),
        helper.make_node("ReduceMean", [source, out + "_axes"], [out], keepdims=1),
    ]


def grounding_dino_model(path):
    img = helper.make_tensor_value_info("img", TensorProto.FLOAT, [1, 3, "height", "width"])
    ins = [
        img,
        helper.make_tensor_value_info("input_ids", TensorProto.INT64, [1, "seq_len"]),
        helper.make_tensor_value_info("attention_mask", TensorProto.BOOL, [1, "seq_len"]),
        helper.make_tensor_value_info("position_ids", TensorProto.INT64, [1, "seq_len"]),
        helper.make_tensor_value_info("token_type_ids", TensorProto.INT64, [1, "seq_len"]),
        helper.make_tensor_value_info("text_token_mask", TensorProto.BOOL, [1, "seq_len", "seq_len"]),
    ]
    outs = [
        helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 900, 256]),
        helper.make_tensor_value_info("boxes", TensorProto.FLOAT, [1, 900, 4]),
    ]
    n = []
    n += bright_nodes("img", "lum")
    n += [
        const("bright_t", np.array(BRIGHT, dtype=np.float32)),
        helper.make_node("Greater", ["lum", "bright_t"], ["is_bright"]),
        helper.make_node("Cast", ["is_bright"], ["b"], to=TensorProto.FLOAT),  # [1,1,H,W]
        helper.make_node("Shape", ["img"], ["img_shape"]),
        const("i2", np.array([2], dtype=np.int64)),
        const("i3", np.array([3], dtype=np.int64)),
        helper.make_node("Gather", ["img_shape", "i2"], ["h_i"], axis=0),
        helper.make_node("Gather", ["img_shape", "i3"], ["w_i"], axis=0),
        helper.make_node("Cast", ["h_i"], ["h_f"], to=TensorProto.FLOAT),
        helper.make_node("Cast", ["w_i"], ["w_f"], to=TensorProto.FLOAT),
        const("zero_f", np.array(0.0, dtype=np.float32)),
        const("one_f", np.array(1.0, dtype=np.float32)),
        const("two_f", np.array(2.0, dtype=np.float32)),
        helper.make_node("Squeeze", ["h_f"], ["h_s"]),
        helper.make_node("Squeeze", ["w_f"], ["w_s"]),
        helper.make_node("Range", ["zero_f", "w_s", "one_f"], ["xs"]),  # 0..W-1
        helper.make_node("Range", ["zero_f", "h_s", "one_f"], ["ys0"]),
        const("col_shape", np.array([-1, 1], dtype=np.int64)),
        helper.make_node("Reshape", ["ys0", "col_shape"], ["ys"]),  # [H,1]
        # right/bottom edges of bright pixels: max of b * (x + 1) / W
        helper.make_node("Add", ["xs", "one_f"], ["xs1"]),
        helper.make_node("Div", ["xs1", "w_f"], ["xr"]),
        helper.make_node("Mul", ["b", "xr"], ["bxr"]),
        helper.make_node("ReduceMax", ["bxr"], ["x2"], keepdims=0),
        helper.make_node("Add", ["ys", "one_f"], ["ys1"]),
        helper.make_node("Div", ["ys1", "h_f"], ["yb"]),
        helper.make_node("Mul", ["b", "yb"], ["byb"]),
        helper.make_node("ReduceMax", ["byb"], ["y2"], keepdims=0),
        # left/top edges: 1 - max of b * (1 - x / W)
        helper.make_node("Div", ["xs", "w_f"], ["xl0"]),
        helper.make_node("Sub", ["one_f", "xl0"], ["xl"]),
        helper.make_node("Mul", ["b", "xl"], ["bxl"]),
        helper.make_node("ReduceMax", ["bxl"], ["x1c"], keepdims=0),
        helper.make_node("Sub", ["one_f", "x1c"], ["x1"]),
        helper.make_node("Div", ["ys0", "h_f"], ["yt0"]),
        helper.make_node("Reshape", ["yt0", "col_shape"], ["yt0c"]),
        helper.make_node("Sub", ["one_f", "yt0c"], ["yt"]),
        helper.make_node("Mul", ["b", "yt"], ["byt"]),
        helper.make_node("ReduceMax", ["byt"], ["y1c"], keepdims=0),
        helper.make_node("Sub", ["one_f", "y1c"], ["y1"]),
        helper.make_node("Add", ["x1", "x2"], ["sx"]),
        helper.make_node("Div", ["sx", "two_f"], ["cx"]),
        helper.make_node("Add", ["y1", "y2"], ["sy"]),
        helper.make_node("Div", ["sy", "two_f"], ["cy"]),
        helper.make_node("Sub", ["x2", "x1"], ["bw"]),
        helper.make_node("Sub", ["y2", "y1"], ["bh"]),
        const("axis0", np.array([0], dtype=np.int64)),
        helper.make_node("Unsqueeze", ["cx", "axis0"], ["cx1"]),
        helper.make_node("Unsqueeze", ["cy", "axis0"], ["cy1"]),
        helper.make_node("Unsqueeze", ["bw", "axis0"], ["bw1"]),
        helper.make_node("Unsqueeze", ["bh", "axis0"], ["bh1"]),
        helper.make_node("Concat", ["cx1", "cy1", "bw1", "bh1"], ["box0"], axis=0),
        const("box_shape", np.array([1, 1, 4], dtype=np.int64)),
        helper.make_node("Reshape", ["box0", "box_shape"], ["box0r"]),
        const("box1", np.array([0.2, 0.2, 0.1, 0.1], dtype=np.float32).reshape(1, 1, 4)),
        const("box_rest", np.tile(np.array([0.5, 0.5, 0.05, 0.05], dtype=np.float32), (1, 898, 1))),
        helper.make_node("Concat", ["box0r", "box1", "box_rest"], ["boxes"], axis=1),
        # query 0's logits: +4 on word tokens with the attention mask set, -4 elsewhere in L
        const("first_word", np.array(FIRST_WORD_ID, dtype=np.int64)),
        helper.make_node("Less", ["input_ids", "first_word"], ["is_special"]),
        helper.make_node("Not", ["is_special"], ["is_word"]),
        helper.make_node("And", ["is_word", "attention_mask"], ["attend_word"]),
        helper.make_node("Cast", ["attend_word"], ["wf"], to=TensorProto.FLOAT),
        const("eight", np.array(8.0, dtype=np.float32)),
        const("four", np.array(4.0, dtype=np.float32)),
        helper.make_node("Mul", ["wf", "eight"], ["wf8"]),
        helper.make_node("Sub", ["wf8", "four"], ["row0"]),  # [1,L]
        # the other text inputs enter with weight zero (a real export consumes all of them)
        helper.make_node("Cast", ["position_ids"], ["pos_f"], to=TensorProto.FLOAT),
        helper.make_node("Cast", ["token_type_ids"], ["tt_f"], to=TensorProto.FLOAT),
        helper.make_node("Cast", ["text_token_mask"], ["ttm_f"], to=TensorProto.FLOAT),
        helper.make_node("ReduceSum", ["pos_f"], ["pos_s"], keepdims=0),
        helper.make_node("ReduceSum", ["tt_f"], ["tt_s"], keepdims=0),
        helper.make_node("ReduceSum", ["ttm_f"], ["ttm_s"], keepdims=0),
        helper.make_node("Add", ["pos_s", "tt_s"], ["aux0"]),
        helper.make_node("Add", ["aux0", "ttm_s"], ["aux1"]),
        helper.make_node("Mul", ["aux1", "zero_f"], ["aux"]),
        helper.make_node("Add", ["row0", "aux"], ["row0w"]),
        # no bright pixel: query 0 scores -10 everywhere (nothing to detect)
        helper.make_node("ReduceMax", ["b"], ["any_bright"], keepdims=0),
        helper.make_node("Mul", ["row0w", "any_bright"], ["row0k"]),
        helper.make_node("Sub", ["any_bright", "one_f"], ["none_bright"]),
        const("ten", np.array(10.0, dtype=np.float32)),
        helper.make_node("Mul", ["none_bright", "ten"], ["row0n"]),
        helper.make_node("Add", ["row0k", "row0n"], ["row0a"]),
        # pad to 256 with -10
        helper.make_node("Shape", ["input_ids"], ["ids_shape"]),
        const("i1", np.array([1], dtype=np.int64)),
        helper.make_node("Gather", ["ids_shape", "i1"], ["seq_len"], axis=0),
        const("max_len", np.array([256], dtype=np.int64)),
        helper.make_node("Sub", ["max_len", "seq_len"], ["pad_right"]),
        const("pad_left", np.array([0, 0, 0], dtype=np.int64)),
        helper.make_node("Concat", ["pad_left", "pad_right"], ["pads"], axis=0),
        const("minus_ten", np.array(-10.0, dtype=np.float32)),
        helper.make_node("Pad", ["row0a", "pads", "minus_ten"], ["row0p"], mode="constant"),
        const("row_shape", np.array([1, 1, 256], dtype=np.int64)),
        helper.make_node("Reshape", ["row0p", "row_shape"], ["logits0"]),
        const("logits1", np.concatenate([[6.0], np.full(255, -3.0)]).astype(np.float32).reshape(1, 1, 256)),
        const("logits_rest", np.full((1, 898, 256), -10.0, dtype=np.float32)),
        helper.make_node("Concat", ["logits0", "logits1", "logits_rest"], ["logits"], axis=1),
    ]
    save(helper.make_graph(n, "grounding_dino_standin", ins, outs), path)


def sam2_encoder(path):
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 1024, 1024])
    outs = [
        helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, [1, 32, 256, 256]),
        helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, [1, 64, 128, 128]),
        helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, [1, 256, 64, 64]),
    ]
    n = bright_nodes("image", "lum")
    n += [
        helper.make_node("AveragePool", ["lum"], ["p4"], kernel_shape=[4, 4], strides=[4, 4]),
        helper.make_node("AveragePool", ["p4"], ["p8"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("AveragePool", ["p8"], ["p16"], kernel_shape=[2, 2], strides=[2, 2]),
        const("s0", np.array([1, 32, 256, 256], dtype=np.int64)),
        const("s1", np.array([1, 64, 128, 128], dtype=np.int64)),
        const("s2", np.array([1, 256, 64, 64], dtype=np.int64)),
        helper.make_node("Expand", ["p4", "s0"], ["high_res_feats_0"]),
        helper.make_node("Expand", ["p8", "s1"], ["high_res_feats_1"]),
        helper.make_node("Expand", ["p16", "s2"], ["image_embed"]),
    ]
    save(helper.make_graph(n, "sam2_encoder_standin", [image], outs), path)


def sam2_decoder(path):
    ins = [
        helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, [1, 256, 64, 64]),
        helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, [1, 32, 256, 256]),
        helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, [1, 64, 128, 128]),
        helper.make_tensor_value_info("point_coords", TensorProto.FLOAT, [1, "num_points", 2]),
        helper.make_tensor_value_info("point_labels", TensorProto.FLOAT, [1, "num_points"]),
        helper.make_tensor_value_info("mask_input", TensorProto.FLOAT, [1, 1, 256, 256]),
        helper.make_tensor_value_info("has_mask_input", TensorProto.FLOAT, [1]),
    ]
    outs = [
        helper.make_tensor_value_info("masks", TensorProto.FLOAT, [1, 3, 256, 256]),
        helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, [1, 3]),
    ]
    centres = ((np.arange(256, dtype=np.float32) + 0.5) * 4.0)
    n = [
        const("st0", np.array([0], dtype=np.int64)),
        const("en1", np.array([1], dtype=np.int64)),
        const("ax1", np.array([1], dtype=np.int64)),
        helper.make_node("Slice", ["high_res_feats_0", "st0", "en1", "ax1"], ["lum"]),  # [1,1,256,256]
        const("bright_t", np.array(BRIGHT, dtype=np.float32)),
        const("gain", np.array(8.0, dtype=np.float32)),
        helper.make_node("Sub", ["lum", "bright_t"], ["lum_d"]),
        helper.make_node("Mul", ["lum_d", "gain"], ["lum_g"]),
        helper.make_node("Tanh", ["lum_g"], ["bright"]),
        # the box: points 0 and 1, in the 1024 frame
        helper.make_node("Gather", ["point_coords", "st0"], ["p0"], axis=1),  # [1,1,2]
        helper.make_node("Gather", ["point_coords", "en1"], ["p1"], axis=1),
        helper.make_node("Gather", ["p0", "st0"], ["x1"], axis=2),  # [1,1,1]
        helper.make_node("Gather", ["p0", "en1"], ["y1"], axis=2),
        helper.make_node("Gather", ["p1", "st0"], ["x2"], axis=2),
        helper.make_node("Gather", ["p1", "en1"], ["y2"], axis=2),
        const("xs", centres.reshape(1, 1, 1, 256)),
        const("ys", centres.reshape(1, 1, 256, 1)),
        const("shape4", np.array([1, 1, 1, 1], dtype=np.int64)),
        helper.make_node("Reshape", ["x1", "shape4"], ["x1r"]),
        helper.make_node("Reshape", ["y1", "shape4"], ["y1r"]),
        helper.make_node("Reshape", ["x2", "shape4"], ["x2r"]),
        helper.make_node("Reshape", ["y2", "shape4"], ["y2r"]),
        helper.make_node("GreaterOrEqual", ["xs", "x1r"], ["gx1"]),
        helper.make_node("LessOrEqual", ["xs", "x2r"], ["lx2"]),
        helper.make_node("GreaterOrEqual", ["ys", "y1r"], ["gy1"]),
        helper.make_node("LessOrEqual", ["ys", "y2r"], ["ly2"]),
        helper.make_node("And", ["gx1", "lx2"], ["in_x"]),
        helper.make_node("And", ["gy1", "ly2"], ["in_y"]),
        helper.make_node("And", ["in_x", "in_y"], ["inside_b"]),  # [1,1,256,256]
        # the labels must be 2 and 3 (a box); otherwise nothing is inside
        helper.make_node("Gather", ["point_labels", "st0"], ["l0"], axis=1),
        helper.make_node("Gather", ["point_labels", "en1"], ["l1"], axis=1),
        const("two", np.array(2.0, dtype=np.float32)),
        const("three", np.array(3.0, dtype=np.float32)),
        helper.make_node("Equal", ["l0", "two"], ["l0ok"]),
        helper.make_node("Equal", ["l1", "three"], ["l1ok"]),
        helper.make_node("And", ["l0ok", "l1ok"], ["labels_ok"]),
        helper.make_node("Reshape", ["labels_ok", "shape4"], ["labels_ok4"]),
        helper.make_node("And", ["inside_b", "labels_ok4"], ["inside_ok"]),
        helper.make_node("Cast", ["inside_ok"], ["inside_f"], to=TensorProto.FLOAT),
        const("one", np.array(1.0, dtype=np.float32)),
        helper.make_node("Mul", ["inside_f", "two"], ["inside2"]),
        helper.make_node("Sub", ["inside2", "one"], ["inside_pm"]),  # +-1
        helper.make_node("Min", ["bright", "inside_pm"], ["mask_good"]),
        helper.make_node("Neg", ["mask_good"], ["mask_neg"]),
        const("mask_none", np.full((1, 1, 256, 256), -1.0, dtype=np.float32)),
        # the unused inputs enter with weight zero
        helper.make_node("ReduceSum", ["image_embed"], ["ie_s"], keepdims=0),
        helper.make_node("ReduceSum", ["high_res_feats_1"], ["h1_s"], keepdims=0),
        helper.make_node("ReduceSum", ["mask_input"], ["mi_s"], keepdims=0),
        helper.make_node("ReduceSum", ["has_mask_input"], ["hm_s"], keepdims=0),
        helper.make_node("Add", ["ie_s", "h1_s"], ["a0"]),
        helper.make_node("Add", ["a0", "mi_s"], ["a1"]),
        helper.make_node("Add", ["a1", "hm_s"], ["a2"]),
        const("zero", np.array(0.0, dtype=np.float32)),
        helper.make_node("Mul", ["a2", "zero"], ["aux"]),
        helper.make_node("Add", ["mask_none", "aux"], ["mask_none_a"]),
        helper.make_node("Concat", ["mask_neg", "mask_good", "mask_none_a"], ["masks"], axis=1),
        const("iou_predictions", np.array([[0.2, 0.9, 0.5]], dtype=np.float32)),
    ]
    save(helper.make_graph(n, "sam2_decoder_standin", ins, outs), path)


def tokenizer_json(path):
    vocab = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "?", ",", "-", "'"]
    assert len(vocab) == FIRST_WORD_ID
    words = [
        "white", "bent", "string", "transparent", "intravenous", "line", "medical", "plastic",
        "hose", "cable", "tube", "black", "the", "on", "table", "a", "clear", "wire",
    ]
    letters = [chr(c) for c in range(ord("a"), ord("z") + 1)] + [str(d) for d in range(10)]
    vocab += [w for w in words if w not in vocab]
    vocab += [c for c in letters if c not in vocab]
    vocab += ["##" + c for c in letters] + ["##s", "##ing"]
    ids = {tok: i for i, tok in enumerate(vocab)}
    special = [
        {"id": ids[t], "content": t, "single_word": False, "lstrip": False, "rstrip": False,
         "normalized": False, "special": True}
        for t in ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"]
    ]
    doc = {
        "version": "1.0",
        "truncation": None,
        "padding": None,
        "added_tokens": special,
        "normalizer": {"type": "BertNormalizer", "clean_text": True, "handle_chinese_chars": True,
                       "strip_accents": None, "lowercase": True},
        "pre_tokenizer": {"type": "BertPreTokenizer"},
        "post_processor": {
            "type": "TemplateProcessing",
            "single": [{"SpecialToken": {"id": "[CLS]", "type_id": 0}}, {"Sequence": {"id": "A", "type_id": 0}},
                       {"SpecialToken": {"id": "[SEP]", "type_id": 0}}],
            "pair": [{"SpecialToken": {"id": "[CLS]", "type_id": 0}}, {"Sequence": {"id": "A", "type_id": 0}},
                     {"SpecialToken": {"id": "[SEP]", "type_id": 0}}, {"Sequence": {"id": "B", "type_id": 1}},
                     {"SpecialToken": {"id": "[SEP]", "type_id": 1}}],
            "special_tokens": {
                "[CLS]": {"id": "[CLS]", "ids": [ids["[CLS]"]], "tokens": ["[CLS]"]},
                "[SEP]": {"id": "[SEP]", "ids": [ids["[SEP]"]], "tokens": ["[SEP]"]},
            },
        },
        "decoder": {"type": "WordPiece", "prefix": "##", "cleanup": True},
        "model": {"type": "WordPiece", "unk_token": "[UNK]", "continuing_subword_prefix": "##",
                  "max_input_chars_per_word": 100, "vocab": ids},
    }
    with open(path, "w") as f:
        json.dump(doc, f, indent=1)


MANIFEST = """# The project's stand-in models (tools/test-models/make_test_models.py); same signatures as
# the real exports, outputs a known function of the input.
[depth]
file = "{depth}"
[detector]
file = "groundingdino.onnx"
tokenizer = "tokenizer.json"
box_threshold = 0.35
text_threshold = 0.25
[segmenter]
encoder = "sam2_encoder.onnx"
decoder = "sam2_decoder.onnx"
[runtime]
execution_providers = ["cpu"]
intra_threads = 1
"""


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    depth_model(os.path.join(out, "depth_static.onnx"), 518, 518, input_side=518)
    depth_model(os.path.join(out, "depth_dynamic.onnx"), "height", "width")
    depth_model(os.path.join(out, "depth_wrong_signature.onnx"), 512, 512, input_side=512)
    depth_model(os.path.join(out, "depth_nan.onnx"), 518, 518, input_side=518, nan=True)
    grounding_dino_model(os.path.join(out, "groundingdino.onnx"))
    sam2_encoder(os.path.join(out, "sam2_encoder.onnx"))
    sam2_decoder(os.path.join(out, "sam2_decoder.onnx"))
    tokenizer_json(os.path.join(out, "tokenizer.json"))
    with open(os.path.join(out, "corrupt.onnx"), "wb") as f:
        f.write(b"this is not an ONNX model\n" * 4)
    with open(os.path.join(out, "models.toml"), "w") as f:
        f.write(MANIFEST.format(depth="depth_static.onnx"))
    with open(os.path.join(out, "models-dynamic.toml"), "w") as f:
        f.write(MANIFEST.format(depth="depth_dynamic.onnx"))
    print(f"test models written to {out}")


if __name__ == "__main__":
    main()
