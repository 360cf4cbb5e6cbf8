//! The embedding phi(s) of a frame: the `Embedder` trait every feature extractor implements (below both `nn`, whose CNNs implement it, and `infer`, which clusters its output).

/// Maps RGB frames to feature vectors phi(s) (the paper's section "Extracting Feature Representations").
pub trait Embedder: Send {
    /// Length of each feature vector.
    fn dim(&self) -> usize;
    /// Embeds a batch of RGB u8 frames, each (H, W, 3) with rows top-down, into an (N, dim) array.
    fn embed(
        &mut self,
        frames: &[ndarray::ArrayView3<'_, u8>],
    ) -> Result<ndarray::Array2<f32>, Error>;
}

/// An embedder's failure, in the implementation's own error type: `nn`'s CNNs and `infer`'s
/// thumbnails fail in different ways, and this module sits below both.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct Error(pub Box<dyn std::error::Error + Send + Sync>);

impl Error {
    /// Wraps an implementation's error.
    pub fn new(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Error(Box::new(e))
    }
}
