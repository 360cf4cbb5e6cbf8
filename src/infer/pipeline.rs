//! The inference pipeline: frames -> embeddings -> DBSCAN -> prototypes -> labels -> Algorithm 1 -> reward machine.

use ndarray::{Array2, ArrayView3, Axis};
use serde::{Deserialize, Serialize};

use super::algorithm::{build_reward_machine, infer_delta_u, AbstractDemo};
use super::align::Shift;
use super::crop::PixelBox;
use super::dbscan::{dbscan, Clustering, DbscanParams};
use super::labeling::LabelingFunction;
use super::params::{
    choose_parameters, dwelling_demos, exclusive_kappa_of, merge_across_takes, merge_bound,
    positive_override, ChosenParameters, InferenceParams, Source,
};
use super::pca::Pca;
use super::prototype::{prototypes, Prototype};
use super::thumbnail::ThumbnailEmbedder;
use super::tone::{Tone, TONE_GRID};
use super::transient::{MaskReport, TransientMask};
use super::{Embedder, Error, Overlap};
use crate::rm::{PropositionId, PrototypeRef, RewardMachine, StateId};

/// Fewest frames a demonstration may have (a dwell, a move and a dwell need more, but
/// fewer cannot even show one change).
pub const MIN_FRAMES: usize = 3;

/// Something worth knowing about an inference run that did not stop it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Diagnostic {
    /// A frame with two or more propositions true (only with `allow_overlap`).
    MultiplePropositions {
        demo: usize,
        frame: usize,
        propositions: Vec<(usize, f64)>,
    },
    /// Dwell and moving frames have overlapping k-distances: some moving frames are core points.
    KDistanceOverlap { dwell_max: f64, moving_min: f64 },
    /// Members of a cluster lie at or beyond kappa from its prototype, so `L` does not label them with it.
    ClusterFramesOutsideKappa {
        state: usize,
        frames: usize,
        max_distance: f64,
    },
    /// A demonstration's first abstract state is not `u0`.
    DemoStartsElsewhere { demo: usize, state: usize },
    /// The demonstrations end in different states; all of them are goals.
    SeveralGoals { goals: Vec<usize> },
    /// A state no transition reaches from `u0`.
    UnreachableState { state: usize },
    /// A dense cluster with fewer than min points dwell frames (a recurring pause, not a
    /// sub-goal); its frames became noise. `demo`/`frame` is its first frame.
    DiscardedCluster {
        frames: usize,
        dwell_frames: usize,
        demo: usize,
        frame: usize,
    },
    /// Step 4b: the takes' start views lie farther apart (`S`) than the merge bound
    /// (`C D`), so one sub-goal's views in two takes may stay two states.
    TakesApartBeyondMergeBound {
        /// The pairs of demonstrations whose start views lie beyond the bound, farthest
        /// first: (demo, its start frames first..=last) twice, and their distance.
        #[serde(default)]
        pairs: Vec<super::params::StartPair>,
        start_spread: f64,
        bound: f64,
        cap: f64,
    },
    /// Step 0: the transient cells would hide every change between two rests of a
    /// demonstration, so no mask was used.
    MaskWouldHideSubgoal {
        demo: usize,
        rests: (usize, usize),
        cells: usize,
    },
}

impl std::fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Diagnostic::MultiplePropositions { demo, frame, propositions } => {
                let ps: Vec<String> = propositions.iter().map(|(p, d)| format!("p{p} at distance {d:.4}")).collect();
                write!(f, "demo {demo} frame {frame} has several propositions true: {}", ps.join(", "))
            }
            Diagnostic::KDistanceOverlap { dwell_max, moving_min } => write!(
                f,
                "k-distances of dwell frames (up to {dwell_max:.4}) and moving frames (from {moving_min:.4}) overlap; eps keeps every dwell dense"
            ),
            Diagnostic::ClusterFramesOutsideKappa { state, frames, max_distance } => write!(
                f,
                "{frames} frames of the cluster of u{state} are not labelled p{state} (up to {max_distance:.4} from its prototype)"
            ),
            Diagnostic::DemoStartsElsewhere { demo, state } => {
                write!(f, "demo {demo} starts in u{state}, not in u0")
            }
            Diagnostic::SeveralGoals { goals } => write!(f, "the demonstrations end in different states {goals:?}; all are goal states"),
            Diagnostic::UnreachableState { state } => write!(f, "u{state} cannot be reached from u0"),
            Diagnostic::DiscardedCluster { frames, dwell_frames, demo, frame } => write!(
                f,
                "a dense cluster of {frames} frames ({dwell_frames} in dwells, from demo {demo} frame {frame}) is not a sub-goal and was dropped"
            ),
            Diagnostic::TakesApartBeyondMergeBound { pairs, start_spread, bound, cap } => {
                write!(
                    f,
                    "the takes' start views lie up to {start_spread:.4} apart, beyond the merge across takes ({bound:.4} = {cap} x the smallest sub-goal change D): one sub-goal's views in two takes may stay two states. If every take shows the sub-goals in one order, --merge-cap 1.414 merges farther; with takes of different orders it can also merge two sub-goals (docs/robustness.md#the-merge-cap)"
                )?;
                const SHOWN: usize = 5;
                let named: Vec<String> = pairs
                    .iter()
                    .take(SHOWN)
                    .map(|p| {
                        let ((a0, a1), (b0, b1)) = p.frames;
                        format!(
                            "demo {} frames {a0}-{a1} and demo {} frames {b0}-{b1}: {:.4}",
                            p.demos.0, p.demos.1, p.distance
                        )
                    })
                    .collect();
                write!(
                    f,
                    ". The start views beyond it ({} pair{}{}): {}. Look at those frames: a camera moved or a light changed between the takes shows there",
                    pairs.len(),
                    if pairs.len() == 1 { "" } else { "s" },
                    if pairs.len() > SHOWN { format!(", the {SHOWN} farthest named") } else { String::new() },
                    named.join("; ")
                )
            }
            Diagnostic::MaskWouldHideSubgoal { demo, rests, cells } => write!(
                f,
                "step 0 found {cells} transient cells, but they hold every change between rests {} and {} of demo {demo}; no cell was masked",
                rests.0, rests.1
            ),
        }
    }
}

/// Everything inference produced.
#[derive(Clone, Debug)]
pub struct InferenceResult {
    /// The inferred reward machine; state `u_i` has proposition `p_i` and prototype `prototypes[i]`.
    pub rm: RewardMachine,
    /// The prototype of each state, in state order.
    pub prototypes: Vec<Prototype>,
    /// `L` of eq. 5, in state order, ready for the agent.
    pub labeling: LabelingFunction,
    /// The parameters used and how they were chosen.
    pub params: ChosenParameters,
    /// The abstract demonstration of each demonstration, in state order.
    pub abstract_demos: Vec<AbstractDemo>,
    /// DBSCAN's output (labels are DBSCAN's cluster ids, see `Prototype::cluster`).
    pub clustering: Clustering,
    pub diagnostics: Vec<Diagnostic>,
    /// Step 0: the transient mask the frames were embedded with (`None`: none, or empty).
    pub transient_mask: Option<TransientMask>,
    /// What step 0 found (`None`: not run, or the takes showed no rests to compare).
    pub mask_report: Option<MaskReport>,
    /// Step 0's tone of each take ([`super::tone`]; `None`: under the first take's light,
    /// or not run). Empty when the features were given.
    pub tones: Vec<Option<Tone>>,
    /// Step 0's alignment: each take's shift from the first take's view
    /// ([`super::align`]; all zero where no camera moved). Empty when the features were
    /// given.
    pub shifts: Vec<Shift>,
}

impl InferenceResult {
    /// Records step 0's outcome: the mask (kept only when it masks cells) and its report.
    pub(crate) fn set_mask(&mut self, found: Option<(TransientMask, MaskReport)>) {
        if let Some((mask, report)) = found {
            if let Some(hidden) = report.hidden_change {
                self.diagnostics.push(Diagnostic::MaskWouldHideSubgoal {
                    demo: hidden.0,
                    rests: (hidden.1, hidden.2),
                    cells: report.transient_cells,
                });
            }
            self.transient_mask = (!mask.is_empty()).then_some(mask);
            self.mask_report = Some(report);
        }
    }

    /// A short human-readable report.
    pub fn report(&self) -> String {
        let p = &self.params;
        let src = |s: Source| {
            if s == Source::Automatic {
                "automatic"
            } else {
                "given"
            }
        };
        let loops = self.rm.transitions().filter(|(a, b, _)| a == b).count();
        let mut out = format!(
            "reward machine: {} states, {} transitions ({} self-loops), initial u{}, goal(s) {:?}\n",
            self.rm.num_states(),
            self.rm.num_transitions(),
            loops,
            self.rm.initial().0,
            self.rm.goals().iter().map(|g| g.0).collect::<Vec<_>>()
        );
        out.push_str(&format!(
            "eps = {:.6} ({}), min points = {} ({}), kappa = {:.6} ({})\n",
            p.eps,
            src(p.eps_source),
            p.min_points,
            src(p.min_points_source),
            p.kappa,
            src(p.kappa_source)
        ));
        out.push_str(&format!(
            "still threshold {:.6} (on a moving average over {} frames); dwells per demo {:?}; shortest dwell {} frames; dwell k-distance <= {:.6}, moving k-distance >= {:.6}; exclusive kappa bound {:.6}, prototype separation / 2 {:.6}; largest cluster radius {:.6}\n",
            p.still_threshold, p.dwell_smoothing, p.dwell_lengths, p.shortest_dwell, p.dwell_k_distance_max, p.moving_k_distance_min, p.kappa_exclusive_max, p.kappa_separation, p.cluster_radius_max
        ));
        if let Some(m) = &self.mask_report {
            out.push_str(&format!(
                "transient mask (step 0): {} of {}x{} cells {} (a cell changes between two rests beyond {:.6})\n",
                m.transient_cells,
                m.grid,
                m.grid,
                if m.used { "masked" } else { "transient, none masked" },
                m.change_threshold
            ));
        }
        let toned: Vec<String> = self
            .tones
            .iter()
            .enumerate()
            .filter_map(|(d, t)| {
                t.map(|t| {
                    format!(
                        "demo {d} (gain {:.3} {:.3} {:.3}, offset {:.1} {:.1} {:.1})",
                        t.gain[0], t.gain[1], t.gain[2], t.offset[0], t.offset[1], t.offset[2]
                    )
                })
            })
            .collect();
        let moved: Vec<String> = self
            .shifts
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.is_zero())
            .map(|(d, s)| format!("demo {d} ({s})"))
            .collect();
        if !moved.is_empty() {
            out.push_str(&format!(
                "takes' alignment (step 0): {} of {} takes read shifted onto demo 0's view: {}\n",
                moved.len(),
                self.shifts.len(),
                moved.join(", ")
            ));
        }
        if !toned.is_empty() {
            out.push_str(&format!(
                "takes' tone (step 0): {} of {} takes mapped onto demo 0's colours: {}\n",
                toned.len(),
                self.tones.len(),
                toned.join(", ")
            ));
        }
        if !p.merged_clusters.is_empty() {
            let spread = p
                .start_spread
                .map_or("none (one demonstration)".to_string(), |s| {
                    format!("{s:.6}")
                });
            out.push_str(&format!(
                "merged across takes (means closer than min({}, max(S, D/2)) = {:.6}; sub-goal separation D {:.6}, start spread S {}): {:?}\n",
                match p.merge_cap_source {
                    Source::Automatic => "D".to_string(),
                    Source::Override => format!("{} D, given", p.merge_cap),
                },
                merge_bound(p.subgoal_separation, p.start_spread, p.merge_cap),
                p.subgoal_separation,
                spread,
                p.merged_clusters
            ));
        }
        out.push_str(&format!(
            "DBSCAN: {} clusters, {} noise frames of {}\n",
            self.clustering.num_clusters,
            self.clustering.noise(),
            self.clustering.labels.len()
        ));
        for (i, pr) in self.prototypes.iter().enumerate() {
            out.push_str(&format!(
                "u{i}: prototype demo {} frame {} ({} frames in cluster)\n",
                pr.demo, pr.frame, pr.size
            ));
        }
        for d in &self.diagnostics {
            out.push_str(&format!("note: {d}\n"));
        }
        out
    }
}

/// The transient mask with the frame that fills its cells (cropped as the frames are).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fill<'a> {
    pub mask: &'a TransientMask,
    pub reference: ArrayView3<'a, u8>,
}

/// Crops and embeds one batch of frames into a (frames, `dim`) array, checking its shape;
/// with `tone`, each cropped frame's colours are mapped first ([`Tone`]); with `fill`, the
/// masked cells of each cropped frame are then the reference's.
pub(crate) fn embed_batch(
    chunk: &[ArrayView3<'_, u8>],
    embedder: &mut dyn Embedder,
    crop: Option<PixelBox>,
    tone: Option<&Tone>,
    fill: Option<Fill<'_>>,
    dim: usize,
) -> crate::infer::Result<Array2<f32>> {
    let mut cropped: Vec<ArrayView3<'_, u8>> = match crop {
        Some(c) => chunk
            .iter()
            .map(|f| c.apply(f.view()))
            .collect::<crate::infer::Result<_>>()?,
        None => chunk.to_vec(),
    };
    let toned: Vec<ndarray::Array3<u8>> = match tone {
        Some(t) => cropped.iter().map(|c| t.apply(c.view())).collect(),
        None => Vec::new(),
    };
    if !toned.is_empty() {
        cropped = toned.iter().map(|t| t.view()).collect();
    }
    let filled: Vec<ndarray::Array3<u8>> = match fill {
        Some(f) if !f.mask.is_empty() => cropped
            .iter()
            .map(|c| f.mask.filled(c.view(), f.reference))
            .collect::<crate::infer::Result<_>>()?,
        _ => Vec::new(),
    };
    let e = if filled.is_empty() {
        embedder.embed(&cropped)?
    } else {
        let views: Vec<ArrayView3<'_, u8>> = filled.iter().map(|f| f.view()).collect();
        embedder.embed(&views)?
    };
    if e.dim() != (chunk.len(), dim) {
        return Err(Error::EmbeddingShape {
            frames: chunk.len(),
            dim,
            got: e.shape().to_vec(),
        });
    }
    Ok(e)
}

/// Crops and embeds one demonstration's frames, in batches, checking every shape.
pub fn embed_demo(
    demo: usize,
    frames: &[ArrayView3<'_, u8>],
    embedder: &mut dyn Embedder,
    crop: Option<PixelBox>,
    batch_size: usize,
) -> crate::infer::Result<Array2<f32>> {
    embed_demo_filled(demo, frames, embedder, crop, None, None, batch_size)
}

/// [`embed_demo`] with the take's colours mapped by `tone` and the transient mask's cells
/// filled from its reference.
pub(crate) fn embed_demo_filled(
    demo: usize,
    frames: &[ArrayView3<'_, u8>],
    embedder: &mut dyn Embedder,
    crop: Option<PixelBox>,
    tone: Option<&Tone>,
    fill: Option<Fill<'_>>,
    batch_size: usize,
) -> crate::infer::Result<Array2<f32>> {
    let Some(first) = frames.first() else {
        return Err(Error::TooFewFrames {
            demo,
            frames: 0,
            needed: MIN_FRAMES,
        });
    };
    let expected = first.shape().to_vec();
    for (i, f) in frames.iter().enumerate() {
        if f.shape() != expected.as_slice() || f.shape()[2] != 3 {
            return Err(Error::FrameShape {
                demo,
                frame: i,
                got: f.shape().to_vec(),
                expected: vec![expected[0], expected[1], 3],
            });
        }
    }
    let dim = embedder.dim();
    let mut out = Array2::<f32>::zeros((frames.len(), dim));
    for (b, chunk) in frames.chunks(batch_size.max(1)).enumerate() {
        let e = embed_batch(chunk, embedder, crop, tone, fill, dim)?;
        let lo = b * batch_size.max(1);
        out.slice_mut(ndarray::s![lo..lo + chunk.len(), ..])
            .assign(&e);
    }
    Ok(out)
}

/// Infers the reward machine from raw demonstrations (frames `(H, W, 3)`, rows top-down).
pub fn infer_reward_machine(
    demos: &[Vec<ndarray::Array3<u8>>],
    embedder: &mut dyn Embedder,
    params: &InferenceParams,
) -> crate::infer::Result<InferenceResult> {
    if demos.is_empty() {
        return Err(Error::EmptyDataset);
    }
    for (d, frames) in demos.iter().enumerate() {
        if frames.len() < MIN_FRAMES {
            return Err(Error::TooFewFrames {
                demo: d,
                frames: frames.len(),
                needed: MIN_FRAMES,
            });
        }
    }
    let firsts: Vec<ArrayView3<'_, u8>> = demos.iter().map(|f| f[0].view()).collect();
    let views_of = align_takes(&firsts, params.crop, params.take_align);
    let params = &InferenceParams {
        crop: views_of.base,
        ..params.clone()
    };
    let mut tones = Vec::with_capacity(demos.len());
    let mut features = Vec::with_capacity(demos.len());
    for (d, frames) in demos.iter().enumerate() {
        let crop = views_of.crop(d);
        tones.push(match params.take_tone {
            true => take_tone(frames[0].view(), crop, demos[0][0].view(), params.crop)?,
            false => None,
        });
        let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|f| f.view()).collect();
        features.push(embed_demo_filled(
            d,
            &views,
            embedder,
            crop,
            tones[d].as_ref(),
            None,
            params.batch_size,
        )?);
    }
    let mut mask = None;
    if params.transient_mask {
        // Step 0: the transient mask, on thumbnails of the cropped frames.
        let mut thumbnail = ThumbnailEmbedder::new(MASK_GRID)?;
        let mut thumbs = Vec::with_capacity(demos.len());
        for (d, frames) in demos.iter().enumerate() {
            let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|f| f.view()).collect();
            thumbs.push(embed_demo_filled(
                d,
                &views,
                &mut thumbnail,
                views_of.crop(d),
                tones[d].as_ref(),
                None,
                params.batch_size,
            )?);
        }
        mask = learn_mask(&thumbs, MASK_GRID);
        if let Some((m, _)) = mask.as_ref().filter(|(m, _)| !m.is_empty()) {
            let reference = match params.crop {
                Some(c) => c.apply(demos[0][0].view())?,
                None => demos[0][0].view(),
            };
            let fill = Fill { mask: m, reference };
            for (d, frames) in demos.iter().enumerate() {
                let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|f| f.view()).collect();
                features[d] = embed_demo_filled(
                    d,
                    &views,
                    embedder,
                    views_of.crop(d),
                    tones[d].as_ref(),
                    Some(fill),
                    params.batch_size,
                )?;
            }
        }
    }
    let mut result = infer_from_features(&features, params)?;
    result.tones = tones;
    result.shifts = views_of.shifts;
    result.set_mask(mask);
    Ok(result)
}

/// Where each take's frames are read: step 0's alignment ([`super::align`]).
#[derive(Clone, Debug)]
pub(crate) struct TakeViews {
    /// The region the first take is read in (the crop; for whole frames that moved, the
    /// frame less [`super::align::ALIGN_RADIUS`] pixels on every side).
    pub base: Option<PixelBox>,
    /// Each take's shift from `base` (all zero: every take is read in `base`).
    pub shifts: Vec<Shift>,
    /// The frames' (width, height).
    size: (usize, usize),
}

impl TakeViews {
    /// The region take `d` is read in.
    pub fn crop(&self, d: usize) -> Option<PixelBox> {
        let shift = self.shifts.get(d).copied().unwrap_or(Shift::ZERO);
        self.base
            .map(|b| shift.apply(b, self.size.0, self.size.1).unwrap_or(b))
    }
}

/// Step 0, the takes' alignment ([`super::align`]): each take's shift, estimated on its
/// first frame against the recording's first (`firsts[0]`) over the whole view (the frame
/// less the largest shift on every side: a camera's move shifts all of it). The takes are
/// then read in `crop` (whole frames: that inner region), narrowed where a take's shifted
/// window would leave the frame, so that every take reads the same part of the scene.
/// Where no take moved by a whole pixel, or `enabled` is false, every take is read in
/// `crop` itself.
pub(crate) fn align_takes(
    firsts: &[ArrayView3<'_, u8>],
    crop: Option<PixelBox>,
    enabled: bool,
) -> TakeViews {
    let size = firsts.first().map_or((0, 0), |f| (f.dim().1, f.dim().0));
    let unmoved = TakeViews {
        base: crop,
        shifts: vec![Shift::ZERO; firsts.len()],
        size,
    };
    let probe = super::align::inner_region(size.0, size.1);
    let (true, Some(probe), Some(reference)) = (enabled, probe, firsts.first()) else {
        return unmoved;
    };
    let shifts: Vec<Shift> = firsts
        .iter()
        .map(|f| super::align::estimate(f.view(), reference.view(), probe).unwrap_or(Shift::ZERO))
        .collect();
    if shifts.iter().all(|s| s.is_zero()) {
        return unmoved;
    }
    let wanted = crop.unwrap_or(probe);
    let (w, h) = (size.0 as i64, size.1 as i64);
    let lo_x = shifts.iter().map(|s| i64::from(s.dx)).min().unwrap_or(0);
    let hi_x = shifts.iter().map(|s| i64::from(s.dx)).max().unwrap_or(0);
    let lo_y = shifts.iter().map(|s| i64::from(s.dy)).min().unwrap_or(0);
    let hi_y = shifts.iter().map(|s| i64::from(s.dy)).max().unwrap_or(0);
    let x0 = (wanted.x as i64).max(-lo_x);
    let y0 = (wanted.y as i64).max(-lo_y);
    let x1 = ((wanted.x + wanted.width) as i64).min(w - hi_x);
    let y1 = ((wanted.y + wanted.height) as i64).min(h - hi_y);
    if x1 - x0 < 8 || y1 - y0 < 8 {
        return unmoved;
    }
    TakeViews {
        base: Some(PixelBox {
            x: x0 as usize,
            y: y0 as usize,
            width: (x1 - x0) as usize,
            height: (y1 - y0) as usize,
        }),
        shifts,
        size,
    }
}

/// Step 0, the takes' tone ([`super::tone`]): the map that brings the colours of the take
/// whose first frame is `first` (read in `first_crop`) onto those of the recording's first
/// take (first frame `reference`, read in `crop`); `None` where the two share one light.
pub(crate) fn take_tone(
    first: ArrayView3<'_, u8>,
    first_crop: Option<PixelBox>,
    reference: ArrayView3<'_, u8>,
    crop: Option<PixelBox>,
) -> crate::infer::Result<Option<Tone>> {
    let first = match first_crop {
        Some(c) => c.apply(first)?,
        None => first,
    };
    let reference = match crop {
        Some(c) => c.apply(reference)?,
        None => reference,
    };
    if first.dim() != reference.dim() {
        return Ok(None);
    }
    let mut thumbnail = ThumbnailEmbedder::new(TONE_GRID)?;
    let t = thumbnail.embed_frames(&[first, reference])?;
    Ok(Tone::fit(t.row(0), t.row(1)))
}

/// Cells per side of the transient mask when the embedder is not a thumbnail (a
/// thumbnail embedder's mask has its own grid, so that the mask fills its cells exactly).
pub const MASK_GRID: usize = 16;

/// Step 0 ([`super::transient`]): the transient mask of the recording, from each
/// demonstration's thumbnails at `grid` cells a side (cropped frames).
pub(crate) fn learn_mask(
    thumbs: &[Array2<f32>],
    grid: usize,
) -> Option<(TransientMask, MaskReport)> {
    let found = super::transient::learn(thumbs, grid);
    if let Some((m, r)) = &found {
        tracing::debug!(
            cells = m.cells.len(),
            transient = r.transient_cells,
            used = r.used,
            "inference: step 0, the transient mask"
        );
    }
    found
}

/// Infers the reward machine from the embeddings `phi(s)` of each demonstration (one row per frame).
///
/// Steps: optional PCA; eps and min points ([`choose_parameters`], unless given); DBSCAN
/// on all frames of all demonstrations; clusters without min points dwell frames are
/// dropped; cluster means and prototypes (eq. 3-4); kappa (the largest keeping the
/// propositions exclusive on every frame, unless given); `L(s)` of every frame (eq. 5),
/// failing with [`Error::PropositionsNotExclusive`] (frames and distances) if a frame has
/// two propositions true, unless `allow_overlap`; the abstract demonstrations;
/// Algorithm 1; the machine.
///
/// States are numbered in order of first appearance in the abstract demonstrations
/// (demonstration 0 first), so the initial state `u0` is the state of the first
/// labelled frames of demonstration 0, i.e. the cluster of its first frames; every
/// demonstration is expected to start there (a diagnostic says otherwise). The goal
/// state is the state of the last labelled frame of each demonstration, i.e. the
/// cluster of its last frames; if demonstrations end in different states, all of them
/// are goals and a diagnostic says so.
pub fn infer_from_features(
    features: &[Array2<f32>],
    params: &InferenceParams,
) -> crate::infer::Result<InferenceResult> {
    let clock = std::time::Instant::now();
    let frames = stack_demonstrations(features)?;
    let (pca, y) = project(frames.x, params.pca_dim)?;
    let (ranges, frame_of) = (frames.ranges, frames.frame_of);
    let mut diagnostics = Vec::new();

    // Steps 1-4c: the parameters, DBSCAN and the sub-goal clusters.
    let mut sub = subgoal_clusters(
        y.view(),
        &ranges,
        &frame_of,
        params,
        &mut diagnostics,
        clock,
    )?;

    // Eq. 3-5 and step 5: the prototypes, kappa and L(s) of every frame, with the states
    // numbered in order of first appearance.
    let labelled = label_states(y.view(), &frame_of, pca, &mut sub, params, &mut diagnostics)?;
    tracing::debug!(
        seconds = clock.elapsed().as_secs_f64(),
        "inference: prototypes, kappa and labels done"
    );

    // The abstract demonstrations, u0 and the goal(s).
    let abstract_demos = labelled.states.abstract_demos(&labelled.labels, &ranges);
    let goals = goal_states(&abstract_demos, labelled.labeling.kappa, &mut diagnostics)?;

    // Algorithm 1, the machine and its shaping potentials.
    let rm = reward_machine_of(
        &abstract_demos,
        &labelled.prototypes,
        &goals,
        params.gamma,
        &mut diagnostics,
    )?;
    Ok(InferenceResult {
        rm,
        prototypes: labelled.prototypes,
        labeling: labelled.labeling,
        params: sub.chosen,
        abstract_demos,
        clustering: sub.clustering,
        diagnostics,
        transient_mask: None,
        mask_report: None,
        tones: Vec::new(),
        shifts: Vec::new(),
    })
}

/// Steps 1-3 of the parameter choice (eps and min points), DBSCAN over every frame of
/// every demonstration, then steps 4-4c: the sub-goal clusters, one per sub-goal whatever
/// take showed it.
fn subgoal_clusters(
    y: ndarray::ArrayView2<'_, f64>,
    ranges: &[std::ops::Range<usize>],
    frame_of: &[(usize, usize)],
    params: &InferenceParams,
    diagnostics: &mut Vec<Diagnostic>,
    clock: std::time::Instant,
) -> crate::infer::Result<SubgoalClusters> {
    let (mut chosen, dwells) = choose_parameters(y, ranges, params)?;
    tracing::debug!(
        seconds = clock.elapsed().as_secs_f64(),
        "inference: parameters (steps 1-3)"
    );
    if chosen.eps_source == Source::Automatic
        && chosen.dwell_k_distance_max >= chosen.moving_k_distance_min
    {
        diagnostics.push(Diagnostic::KDistanceOverlap {
            dwell_max: chosen.dwell_k_distance_max,
            moving_min: chosen.moving_k_distance_min,
        });
    }
    let mut clustering = dbscan(
        y,
        DbscanParams::new(chosen.eps, chosen.min_points)?,
        params.search,
    )?;
    tracing::debug!(
        seconds = clock.elapsed().as_secs_f64(),
        "inference: DBSCAN done"
    );
    let mut take_protos = Vec::new();
    if let Some(d) = &dwells {
        let (in_dwell, _) = d.masks(ranges, y.nrows());
        keep_subgoal_clusters(
            &mut clustering,
            &in_dwell,
            frame_of,
            chosen.min_points,
            diagnostics,
        );
        let start_pairs;
        (take_protos, start_pairs) =
            join_takes(y, &mut clustering, &in_dwell, frame_of, &mut chosen);
        if let Some(spread) = chosen.start_spread {
            let bound = merge_bound(chosen.subgoal_separation, Some(spread), chosen.merge_cap);
            if spread > bound {
                diagnostics.push(Diagnostic::TakesApartBeyondMergeBound {
                    pairs: start_pairs
                        .into_iter()
                        .filter(|p| p.distance > bound)
                        .collect(),
                    start_spread: spread,
                    bound,
                    cap: chosen.merge_cap,
                });
            }
        }
    }
    if clustering.num_clusters < 2 {
        return Err(Error::TooFewClusters {
            eps: chosen.eps,
            min_points: chosen.min_points,
            found: clustering.num_clusters,
            points: y.nrows(),
        });
    }
    tracing::debug!(
        seconds = clock.elapsed().as_secs_f64(),
        "inference: steps 4-4c done"
    );
    Ok(SubgoalClusters {
        chosen,
        clustering,
        take_protos,
    })
}

/// The outcome of steps 1-4c.
struct SubgoalClusters {
    chosen: ChosenParameters,
    clustering: Clustering,
    /// The take views, each with the cluster of its state ([`take_views`]).
    take_protos: Vec<(usize, Vec<f64>)>,
}

/// The labelled frames: the prototypes and labeling function in state order, the state
/// order itself and `L(s)` of every frame (propositions numbered by state).
struct LabelledStates {
    prototypes: Vec<Prototype>,
    labeling: LabelingFunction,
    states: StateOrder,
    labels: Vec<Vec<PropositionId>>,
}

/// Eq. 3-4: the prototypes; step 5: kappa; eq. 5: `L(s)` of every frame; then the RM's
/// states in order of first appearance, so u0 is the state of the first labelled frames.
/// The distances of every frame to every proposition are computed once, for kappa, the
/// labels and the cover check (which records the largest cluster radius in `sub.chosen`).
fn label_states(
    y: ndarray::ArrayView2<'_, f64>,
    frame_of: &[(usize, usize)],
    pca: Option<Pca>,
    sub: &mut SubgoalClusters,
    params: &InferenceParams,
    diagnostics: &mut Vec<Diagnostic>,
) -> crate::infer::Result<LabelledStates> {
    let (clustering, chosen) = (&sub.clustering, &mut sub.chosen);
    let take_protos = std::mem::take(&mut sub.take_protos);
    let protos = prototypes(y, clustering, frame_of);
    let mut cluster_labeling = LabelingFunction {
        prototypes: protos.iter().map(|p| p.feature.clone()).collect(),
        kappa: f64::NAN,
        pca: pca.clone(),
        take_prototypes: take_protos,
    };
    let distance = cluster_labeling.distance_matrix(y);
    let kappa = choose_kappa(&cluster_labeling, distance.view(), params, chosen)?;
    cluster_labeling.kappa = kappa;
    let (labels, mut overlaps) = label_frames(&cluster_labeling, distance.view(), frame_of);

    let states = StateOrder::of(&labels, clustering.num_clusters);
    for o in &mut overlaps {
        for (p, _) in o.propositions.iter_mut() {
            *p = states.state_of_cluster[*p];
        }
    }
    refuse_overlaps(overlaps, kappa, params.allow_overlap, diagnostics)?;
    let protos: Vec<Prototype> = states.order.iter().map(|&c| protos[c].clone()).collect();
    let labeling = LabelingFunction {
        prototypes: protos.iter().map(|p| p.feature.clone()).collect(),
        kappa,
        pca,
        take_prototypes: cluster_labeling
            .take_prototypes
            .iter()
            .map(|(c, f)| (states.state_of_cluster[*c], f.clone()))
            .collect(),
    };
    chosen.cluster_radius_max =
        cover_check(&protos, clustering, distance.view(), kappa, diagnostics);
    Ok(LabelledStates {
        prototypes: protos,
        labeling,
        states,
        labels,
    })
}

/// The RM's states: the clusters numbered in order of first appearance in the labelled
/// frames, so u0 is the state of the first labelled frames.
struct StateOrder {
    /// The cluster of each state.
    order: Vec<usize>,
    /// The state of each cluster.
    state_of_cluster: Vec<usize>,
}

impl StateOrder {
    fn of(labels: &[Vec<PropositionId>], clusters: usize) -> Self {
        let order = order_of_first_appearance(labels, clusters);
        let mut state_of_cluster = vec![0; clusters];
        for (s, &c) in order.iter().enumerate() {
            state_of_cluster[c] = s;
        }
        StateOrder {
            order,
            state_of_cluster,
        }
    }

    /// Each demonstration's frames as the sets of propositions true in them, in state
    /// numbers: the abstract demonstrations.
    fn abstract_demos(
        &self,
        labels: &[Vec<PropositionId>],
        ranges: &[std::ops::Range<usize>],
    ) -> Vec<AbstractDemo> {
        let relabel = |l: &Vec<PropositionId>| -> Vec<PropositionId> {
            let mut v: Vec<PropositionId> = l
                .iter()
                .map(|p| PropositionId(self.state_of_cluster[p.0]))
                .collect();
            v.sort();
            v
        };
        ranges
            .iter()
            .map(|r| labels[r.clone()].iter().map(relabel).collect())
            .collect()
    }
}

/// Frames where several propositions hold: an error naming them, or with `allow_overlap`
/// one diagnostic each.
fn refuse_overlaps(
    overlaps: Vec<Overlap>,
    kappa: f64,
    allow_overlap: bool,
    diagnostics: &mut Vec<Diagnostic>,
) -> crate::infer::Result<()> {
    if overlaps.is_empty() {
        return Ok(());
    }
    if !allow_overlap {
        return Err(Error::PropositionsNotExclusive {
            kappa,
            count: overlaps.len(),
            overlaps,
        });
    }
    diagnostics.extend(
        overlaps
            .into_iter()
            .map(|o| Diagnostic::MultiplePropositions {
                demo: o.demo,
                frame: o.frame,
                propositions: o.propositions,
            }),
    );
    Ok(())
}

/// Algorithm 1 on the abstract demonstrations from `u0` = state 0, then the machine with
/// one state per prototype, its goals and the potential-based shaping for `gamma`; a
/// diagnostic for each state no transition reaches.
fn reward_machine_of(
    abstract_demos: &[AbstractDemo],
    protos: &[Prototype],
    goals: &[StateId],
    gamma: Option<f64>,
    diagnostics: &mut Vec<Diagnostic>,
) -> crate::infer::Result<RewardMachine> {
    let k = protos.len();
    let u0 = StateId(0);
    let delta_u = infer_delta_u(abstract_demos, u0, |p| StateId(p.0));
    let refs: Vec<PrototypeRef> = protos
        .iter()
        .map(|p| PrototypeRef {
            demo: p.demo,
            frame: p.frame,
        })
        .collect();
    let mut rm = build_reward_machine(k, &refs, u0, goals, &delta_u)?;
    rm.set_shaping(gamma)?;
    let mut reached = vec![false; k];
    reached[0] = true;
    for &(_, _, v) in &delta_u {
        reached[v.0] = true;
    }
    for (s, r) in reached.iter().enumerate() {
        if !r {
            diagnostics.push(Diagnostic::UnreachableState { state: s });
        }
    }
    Ok(rm)
}

/// Every frame of every demonstration, checked and stacked: one row per frame.
struct StackedFrames {
    /// The rows of each demonstration.
    ranges: Vec<std::ops::Range<usize>>,
    /// (demonstration, frame) of each row.
    frame_of: Vec<(usize, usize)>,
    x: Array2<f64>,
}

/// Stacks the embeddings of the demonstrations, refusing a demonstration that is too short,
/// of another width, or not finite.
fn stack_demonstrations(features: &[Array2<f32>]) -> crate::infer::Result<StackedFrames> {
    if features.is_empty() {
        return Err(Error::EmptyDataset);
    }
    let dim = features[0].ncols();
    let mut ranges = Vec::with_capacity(features.len());
    let mut frame_of = Vec::new();
    for (d, f) in features.iter().enumerate() {
        if f.nrows() < MIN_FRAMES {
            return Err(Error::TooFewFrames {
                demo: d,
                frames: f.nrows(),
                needed: MIN_FRAMES,
            });
        }
        if f.ncols() != dim {
            return Err(Error::FeatureDim {
                demo: d,
                got: f.ncols(),
                expected: dim,
            });
        }
        if let Some((t, _)) = f
            .axis_iter(Axis(0))
            .enumerate()
            .find(|(_, r)| r.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::NonFinite { demo: d, frame: t });
        }
        ranges.push(frame_of.len()..frame_of.len() + f.nrows());
        frame_of.extend((0..f.nrows()).map(|t| (d, t)));
    }
    let views: Vec<_> = features.iter().map(|f| f.view()).collect();
    let x = ndarray::concatenate(Axis(0), &views)
        .expect("equal widths checked")
        .mapv(f64::from);
    Ok(StackedFrames {
        ranges,
        frame_of,
        x,
    })
}

/// The optional PCA of the stacked frames, fitted on them, and the frames in its space.
fn project(
    x: Array2<f64>,
    pca_dim: Option<usize>,
) -> crate::infer::Result<(Option<Pca>, Array2<f64>)> {
    match pca_dim {
        Some(k) => {
            let pca = Pca::fit(x.view(), k)?;
            let y = pca.transform(x.view());
            Ok((Some(pca), y))
        }
        None => Ok((None, x)),
    }
}

/// Step 4 of the parameter choice: a cluster is a sub-goal only if min points of its
/// frames are dwell frames; the others (recurring pauses) become noise, each with a
/// diagnostic.
fn keep_subgoal_clusters(
    clustering: &mut Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    min_points: usize,
    diagnostics: &mut Vec<Diagnostic>,
) {
    let mut renumber = vec![None; clustering.num_clusters];
    let mut kept = 0;
    for (c, slot) in renumber.iter_mut().enumerate() {
        let members = clustering.members(c);
        let dwell_frames = members.iter().filter(|&&m| in_dwell[m]).count();
        if dwell_frames >= min_points {
            *slot = Some(kept);
            kept += 1;
        } else {
            let (demo, frame) = frame_of[members[0]];
            diagnostics.push(Diagnostic::DiscardedCluster {
                frames: members.len(),
                dwell_frames,
                demo,
                frame,
            });
        }
    }
    for l in clustering.labels.iter_mut() {
        *l = l.and_then(|c| renumber[c]);
    }
    clustering.num_clusters = kept;
}

/// Steps 4b-4c: the clusters that show one sub-goal in different takes become one
/// ([`merge_across_takes`]); records `D`, `S` and the merged groups in `chosen`. Returns
/// the take views of the states ([`take_views`]), so a frame close to any take's view of a
/// state is labelled with it, and the pairs of start views, farthest first.
fn join_takes(
    y: ndarray::ArrayView2<'_, f64>,
    clustering: &mut Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    chosen: &mut ChosenParameters,
) -> (Vec<(usize, Vec<f64>)>, Vec<super::params::StartPair>) {
    let merge = merge_across_takes(
        y,
        clustering,
        in_dwell,
        frame_of,
        chosen.min_points,
        chosen.merge_cap,
    );
    chosen.subgoal_separation = merge.separation;
    chosen.start_spread = merge.start_spread;
    let group_of = merge.group_of;
    chosen.merged_clusters = (0..clustering.num_clusters)
        .map(|g| {
            (0..group_of.len())
                .filter(|&c| group_of[c] == g)
                .collect::<Vec<_>>()
        })
        .filter(|m| m.len() > 1)
        .collect();
    (
        take_views(y, clustering, in_dwell, frame_of, chosen.min_points),
        merge.start_pairs,
    )
}

/// The take views: for every state that several demonstrations dwell in (min points of
/// their dwell frames), the prototype of each one's view of it (eq. 3-4 over that
/// demonstration's frames of the cluster), with the state's cluster. The cluster's own
/// prototype is one take's frame; another take's view of the state lies up to the start
/// spread away from it, and with a noisy camera a frame lies about as far from any other
/// frame of its own view (Place-2 `--human` with EfficientNet-Lite0: no start frame of
/// take 0 within kappa of the start prototype, a frame of take 1).
fn take_views(
    y: ndarray::ArrayView2<'_, f64>,
    clustering: &Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    min_points: usize,
) -> Vec<(usize, Vec<f64>)> {
    // The view of each (cluster, demonstration) pair that has one, numbered.
    let mut view_of: Vec<std::collections::BTreeMap<usize, usize>> = Vec::new();
    let mut views: Vec<usize> = Vec::new(); // the cluster of each view
    for (c, demos) in dwelling_demos(clustering, in_dwell, frame_of, min_points)
        .into_iter()
        .enumerate()
    {
        let mut of = std::collections::BTreeMap::new();
        if demos.len() >= 2 {
            for d in demos {
                of.insert(d, views.len());
                views.push(c);
            }
        }
        view_of.push(of);
    }
    if views.is_empty() {
        return Vec::new();
    }
    let per_take = Clustering {
        labels: clustering
            .labels
            .iter()
            .zip(frame_of)
            .map(|(l, &(d, _))| l.and_then(|c| view_of[c].get(&d).copied()))
            .collect(),
        core: clustering.core.clone(),
        num_clusters: views.len(),
    };
    prototypes(y, &per_take, frame_of)
        .into_iter()
        .map(|p| (views[p.cluster], p.feature))
        .collect()
}

/// Step 5: kappa, given or the largest that keeps the propositions exclusive on every
/// frame and below the prototypes' separation; records both bounds in `chosen`.
fn choose_kappa(
    labeling: &LabelingFunction,
    distance: ndarray::ArrayView2<'_, f64>,
    params: &InferenceParams,
    chosen: &mut ChosenParameters,
) -> crate::infer::Result<f64> {
    chosen.kappa_exclusive_max = exclusive_kappa_of(distance);
    chosen.kappa_separation = labeling.separation();
    let (kappa, source) =
        match positive_override("kappa", params.kappa, "must be a positive finite number")? {
            Some(k) => (k, Source::Override),
            None => (
                chosen.kappa_exclusive_max.min(chosen.kappa_separation) * (1.0 - 1e-9),
                Source::Automatic,
            ),
        };
    chosen.kappa = kappa;
    chosen.kappa_source = source;
    Ok(kappa)
}

/// Eq. 5 on every frame, from its distances to the propositions; and the frames where
/// more than one proposition holds (propositions numbered by cluster).
fn label_frames(
    labeling: &LabelingFunction,
    distance: ndarray::ArrayView2<'_, f64>,
    frame_of: &[(usize, usize)],
) -> (Vec<Vec<PropositionId>>, Vec<Overlap>) {
    let mut labels = Vec::with_capacity(distance.nrows());
    let mut overlaps = Vec::new();
    for (r, d) in distance.rows().into_iter().enumerate() {
        let d = d.to_slice().expect("a row of a standard-layout matrix");
        let l = labeling.label_from_distances(d);
        if l.len() > 1 {
            overlaps.push(Overlap {
                demo: frame_of[r].0,
                frame: frame_of[r].1,
                propositions: l.iter().map(|p| (p.0, d[p.0])).collect(),
            });
        }
        labels.push(l);
    }
    (labels, overlaps)
}

/// The `k` clusters in order of first appearance in the labels (those never seen last).
fn order_of_first_appearance(labels: &[Vec<PropositionId>], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = Vec::with_capacity(k);
    for l in labels {
        for p in l {
            if !order.contains(&p.0) {
                order.push(p.0);
            }
        }
    }
    order.extend((0..k).filter(|c| !order.contains(c)).collect::<Vec<_>>());
    order
}

/// How well `L` covers each cluster: a diagnostic for each state whose cluster has frames
/// at or beyond kappa from its prototype. Returns the largest member distance of any.
fn cover_check(
    protos: &[Prototype],
    clustering: &Clustering,
    distance: ndarray::ArrayView2<'_, f64>,
    kappa: f64,
    diagnostics: &mut Vec<Diagnostic>,
) -> f64 {
    let mut radius_max: f64 = 0.0;
    for (s, pr) in protos.iter().enumerate() {
        let members = clustering.members(pr.cluster);
        let dists: Vec<f64> = members.iter().map(|&m| distance[[m, pr.cluster]]).collect();
        let far: Vec<f64> = dists.iter().copied().filter(|&d| d >= kappa).collect();
        radius_max = dists.iter().copied().fold(radius_max, f64::max);
        if !far.is_empty() {
            diagnostics.push(Diagnostic::ClusterFramesOutsideKappa {
                state: s,
                frames: far.len(),
                max_distance: far.iter().copied().fold(0.0, f64::max),
            });
        }
    }
    radius_max
}

/// The goal states: the last labelled state of each abstract demonstration (sorted). A
/// demonstration never labelled is an error; one that starts elsewhere than `u0`, or
/// several goals, a diagnostic.
fn goal_states(
    abstract_demos: &[AbstractDemo],
    kappa: f64,
    diagnostics: &mut Vec<Diagnostic>,
) -> crate::infer::Result<Vec<StateId>> {
    let mut goals: Vec<StateId> = Vec::new();
    for (d, ad) in abstract_demos.iter().enumerate() {
        let first = ad.iter().find(|p| !p.is_empty());
        let last = ad.iter().rev().find(|p| !p.is_empty());
        let (Some(first), Some(last)) = (first, last) else {
            return Err(Error::DemoNeverLabelled { demo: d, kappa });
        };
        if first[0].0 != 0 {
            diagnostics.push(Diagnostic::DemoStartsElsewhere {
                demo: d,
                state: first[0].0,
            });
        }
        let g = StateId(last[0].0);
        if !goals.contains(&g) {
            goals.push(g);
        }
    }
    goals.sort();
    if goals.len() > 1 {
        diagnostics.push(Diagnostic::SeveralGoals {
            goals: goals.iter().map(|g| g.0).collect(),
        });
    }
    Ok(goals)
}
