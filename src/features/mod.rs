//! Input pipeline (docs/original-code.md §3, §6): crop and 2× align-corners bilinear upsampling,
//! the Sobel channel, the bed-height channel, augmentations, HOG, and the baselines' feature
//! matrices (`baseline`).

pub mod augment;
pub mod baseline;
pub mod hog;
pub mod preprocess;
