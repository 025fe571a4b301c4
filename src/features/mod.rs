//! Input pipeline (original-method.md §3, §6): crop and 2× align-corners bilinear upsampling,
//! the Sobel channel, the bed-height channel, augmentations and HOG.

pub mod augment;
pub mod preprocess;
