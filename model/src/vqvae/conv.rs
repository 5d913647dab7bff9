//! The conv stacks of the VQ-VAE: residual blocks, encoder and decoder (InterMask's 2D design).
//!
//! Layout `(B, C, J, T)`: channels, joints (the "height"), frames (the "width"). The two
//! down-sampling convs are `Conv2d(kernel (4, 4), stride 2, padding 1)`, so joints go
//! 22 -> 11 -> 5 and time T -> T/2 -> T/4; the decoder mirrors it with nearest upsampling to
//! explicit sizes (5 -> 11 -> 22 joints, i.e. InterMask's scale (2.2, 2) then (2, 2)).
//!
//! Larger skeletons (Inter-X's 56 joints: 56 -> 28 -> 14) get one more joint-only stage to the
//! paper's 5 latent joints: a conv over joints with stride `s = floor(n / 5)` and kernel
//! `n - 4 s` (no padding; 14 -> 5 with stride 2, kernel 6), time untouched; the decoder
//! upsamples joints only (5 -> 14) before its two joint-and-time stages. See
//! [`VqVaeConfig::joint_plan`].

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Dropout, DropoutConfig, PaddingConfig2d};
use burn::tensor::Device;
use burn::tensor::Tensor;
use burn::tensor::activation::relu;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

use crate::config::VqVaeConfig;

fn conv(c_in: usize, c_out: usize, kernel: usize, dilation: usize, device: &Device) -> Conv2d {
    let pad = dilation * (kernel - 1) / 2;
    Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_dilation([dilation, dilation])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .init(device)
}

/// `x + dropout(conv1x1(act(conv3x3_dilated(act(x)))))`.
#[derive(Module, Debug)]
pub struct ResBlock {
    conv_dilated: Conv2d,
    conv_pointwise: Conv2d,
    dropout: Dropout,
}

impl ResBlock {
    pub fn new(width: usize, dilation: usize, dropout: f64, device: &Device) -> Self {
        Self {
            conv_dilated: conv(width, width, 3, dilation, device),
            conv_pointwise: conv(width, width, 1, 1, device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `(B, C, H, W) -> (B, C, H, W)`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let h = self.conv_dilated.forward(relu(x.clone()));
        let h = self.conv_pointwise.forward(relu(h));
        x + self.dropout.forward(h)
    }
}

/// Residual blocks with dilations `growth^(depth-1) .. growth^0` (depth 2, growth 3: 3 then 1).
#[derive(Module, Debug)]
pub struct ResStack {
    blocks: Vec<ResBlock>,
}

impl ResStack {
    pub fn new(config: &VqVaeConfig, device: &Device) -> Self {
        let blocks = (0..config.resnet_depth)
            .rev()
            .map(|level| {
                let dilation = config.dilation_growth.pow(level as u32);
                ResBlock::new(config.width, dilation, config.dropout, device)
            })
            .collect();
        Self { blocks }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.blocks.iter().fold(x, |h, b| b.forward(h))
    }
}

#[derive(Module, Debug)]
pub struct DownBlock {
    conv: Conv2d,
    res: ResStack,
}

/// Motion `(B, d, J, T)` -> latents `(B, d', j, T/4)`.
#[derive(Module, Debug)]
pub struct Encoder {
    /// Per-joint input layer `d -> width` (a 1x1 conv is a linear layer applied to each joint
    /// and frame, which is what InterMask's graph layer amounts to).
    input: Conv2d,
    down: Vec<DownBlock>,
    output: Conv2d,
}

impl Encoder {
    pub fn new(config: &VqVaeConfig, device: &Device) -> Self {
        let plan = config.joint_plan();
        let mut down: Vec<DownBlock> = (0..2)
            .map(|_| DownBlock {
                conv: Conv2dConfig::new([config.width, config.width], [4, 4])
                    .with_stride([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
                res: ResStack::new(config, device),
            })
            .collect();
        if plan.len() == 4 {
            let before = plan[2];
            let stride = before / crate::config::LATENT_JOINTS;
            let kernel = before - (crate::config::LATENT_JOINTS - 1) * stride;
            down.push(DownBlock {
                conv: Conv2dConfig::new([config.width, config.width], [kernel, 3])
                    .with_stride([stride, 1])
                    .with_padding(PaddingConfig2d::Explicit(0, 1, 0, 1))
                    .init(device),
                res: ResStack::new(config, device),
            });
        }
        Self {
            input: conv(config.joint_features, config.width, 1, 1, device),
            down,
            output: conv(config.width, config.code_dim, 3, 1, device),
        }
    }

    /// `(B, d, J, T) -> (B, d', j, T/4)`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut h = relu(self.input.forward(x));
        for block in &self.down {
            h = block.res.forward(block.conv.forward(h));
        }
        self.output.forward(h)
    }
}

#[derive(Module, Debug)]
pub struct UpBlock {
    res: ResStack,
    conv: Conv2d,
    /// Joint rows after the upsampling (11, then 22).
    joints_out: usize,
    /// Time upsampling of this block: 2, or 1 for the joint-only stage of large skeletons.
    time_scale: usize,
}

/// Latents `(B, d', j, n)` -> motion `(B, d, J, 4n)`.
#[derive(Module, Debug)]
pub struct Decoder {
    input: Conv2d,
    up: Vec<UpBlock>,
    post: Conv2d,
    output: Conv2d,
}

impl Decoder {
    pub fn new(config: &VqVaeConfig, device: &Device) -> Self {
        // The encoder's sizes backwards: [.., 11, 22] (or [14, 28, 56]); the first of three
        // stages is the joint-only one.
        let plan = config.joint_plan();
        let stages = plan.len() - 1;
        let up = plan[..stages]
            .iter()
            .rev()
            .enumerate()
            .map(|(i, &joints_out)| UpBlock {
                res: ResStack::new(config, device),
                conv: conv(config.width, config.width, 3, 1, device),
                joints_out,
                time_scale: if stages == 3 && i == 0 { 1 } else { 2 },
            })
            .collect();
        Self {
            input: conv(config.code_dim, config.width, 3, 1, device),
            up,
            post: conv(config.width, config.width, 3, 1, device),
            output: conv(config.width, config.joint_features, 1, 1, device),
        }
    }

    /// `(B, d', j, n) -> (B, d, J, 4n)`.
    pub fn forward(&self, z: Tensor<4>) -> Tensor<4> {
        let mut h = relu(self.input.forward(z));
        for block in &self.up {
            h = block.res.forward(h);
            let [_, _, _, steps] = h.dims();
            let options = InterpolateOptions::new(InterpolateMode::Nearest)
                .with_output_size([block.joints_out, steps * block.time_scale]);
            h = block.conv.forward(interpolate(h, options));
        }
        self.output.forward(relu(self.post.forward(h)))
    }
}
