use burn::prelude::*;
use burn::tensor::Distribution;
use sp_policy::encoder::{EncoderConfig, EncoderPreset, EncoderVariant, StereoEncoder};
use sp_vision::Fpn;
use std::time::Instant;

fn time<T>(name: &str, mut f: impl FnMut() -> T) {
    f();
    let mut v: Vec<f64> = (0..3)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    println!("{name}: {:.0} ms", v[1]);
}

fn main() {
    let device = Device::flex().autodiff();
    let EncoderConfig::Stereo(c) =
        EncoderConfig::preset(EncoderVariant::Stereo, EncoderPreset::CpuSmall, 1, [64, 64])
    else {
        panic!()
    };
    let enc = StereoEncoder::new(&c, &device);
    let net = &enc.views[0];
    let x = Tensor::<4>::random([256, 3, 58, 58], Distribution::Uniform(-1.0, 1.0), &device);
    if false {
        time("backbone fwd", || {
            let s = net.backbone.forward(x.clone());
            let _ = s[3].clone().sum().into_scalar::<f32>();
        });
        time("backbone fwd+bwd", || {
            let s = net.backbone.forward(x.clone());
            let _ = s[3].clone().sum().backward();
        });
    }
    let stages = net.backbone.forward(x.clone());
    let stages: Vec<_> = stages.into_iter().map(|s| s.detach().require_grad()).collect();
    time("fpn fwd+bwd", || {
        let p = net.fpn.forward_from(&stages, 1).swap_remove(0);
        let _ = p.sum().backward();
    });
    let p = net
        .fpn
        .forward_from(&stages, 1)
        .swap_remove(0)
        .detach()
        .require_grad();
    println!("tokens {:?}", p.dims());
    let (l, r) = (p.clone().slice([0..128]), p.clone().slice([128..256]));
    time("transformer fwd", || {
        let z = net.transformer.forward(l.clone(), r.clone());
        let _ = z.sum().into_scalar::<f32>();
    });
    let ld = l.clone().inner();
    let rd = r.clone().inner();
    let t = net.transformer.valid();
    time("transformer inner fwd", || {
        let z = t.forward(ld.clone(), rd.clone());
        let _ = z.sum().into_scalar::<f32>();
    });
    time("transformer fwd+bwd", || {
        let (l, r) = (p.clone().slice([0..128]), p.clone().slice([128..256]));
        let z = net.transformer.forward(l, r);
        let _ = z.sum().backward();
    });
    let lin = burn::nn::LinearConfig::new(64, 256).init(&Device::flex());
    let xt = Tensor::<3>::random([256, 65, 64], Distribution::Uniform(-1.0, 1.0), &Device::flex());
    time("linear 64->256 on 16.6k tokens", || {
        let _ = lin.forward(xt.clone()).sum().into_scalar::<f32>();
    });
    let g = burn::nn::Gelu::new();
    let xg = Tensor::<3>::random([256, 65, 256], Distribution::Uniform(-1.0, 1.0), &Device::flex());
    time("gelu on 16.6k x 256", || {
        let _ = g.forward(xg.clone()).sum().into_scalar::<f32>();
    });
    let q = Tensor::<4>::random(
        [256, 4, 65, 16],
        Distribution::Uniform(-1.0, 1.0),
        &Device::flex(),
    );
    time("qk^T 256x4 heads 65x16", || {
        let _ = q
            .clone()
            .matmul(q.clone().swap_dims(2, 3))
            .sum()
            .into_scalar::<f32>();
    });
    let a = Tensor::<4>::random(
        [256, 4, 65, 65],
        Distribution::Uniform(-1.0, 1.0),
        &Device::flex(),
    );
    time("softmax 256x4x65x65", || {
        let _ = burn::tensor::activation::softmax(a.clone(), 3)
            .sum()
            .into_scalar::<f32>();
    });
    let _ = Fpn::new;
}
