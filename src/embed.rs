//! The embedding phi(s) of a frame: the `Embedder` trait every feature extractor implements (below both `nn`, whose CNNs implement it, and `infer`, which clusters its output).

/// Maps RGB frames to feature vectors phi(s) (the paper's section "Extracting Feature Representations").
pub trait Embedder: Send {
    /// Length of each feature vector.
    fn dim(&self) -> usize;
    /// Embeds a batch of RGB u8 frames, each (H, W, 3) with rows top-down, into an (N, dim) array.
    fn embed(
        &mut self,
        frames: &[ndarray::ArrayView3<'_, u8>],
    ) -> crate::Result<ndarray::Array2<f32>>;
}
