//! Every WGSL kernel against a plain CPU reference on random inputs: sizes that are not
//! multiples of the tiles, row maps into joint buffers, masked keys, huge logits, zero-length
//! streams. Runs on whatever adapter `Gpu::new` finds (lavapipe in CI). The same cases run in
//! headless Chromium's WebGPU from `tests/web_kernels.rs`.
#![cfg(not(target_arch = "wasm32"))]

mod common;

macro_rules! native_tests {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                let Some(g) = common::gpu() else { return };
                pollster::block_on(common::kernel_cases::$name(&g));
            }
        )*
    };
}

native_tests!(
    matmul_matches_cpu_on_odd_sizes_and_activations,
    matmul_row_maps_accumulate_and_no_bias,
    matmul_zero_rows_is_a_no_op_and_bad_shapes_are_errors,
    layer_norm_modulate_matches_cpu,
    rms_norm_heads_touches_only_its_stream,
    rope_xpos_matches_design_formula_and_is_relative,
    pos_add_adds_the_token_row_to_every_head,
    attention_masked_keys_and_odd_lengths,
    attention_is_stable_for_huge_logits_and_honours_the_query_range,
    gelu_and_silu_match_cpu_and_stay_finite,
    gated_residual_with_and_without_gate,
    cfg_combine_and_euler_step_for_one_two_three_passes,
    normalise_then_denormalise_round_trips,
    adapter_is_reported,
    data_velocity_per_row_and_shared_sigma,
    attention_with_a_zero_length_stream_equals_attention_without_it,
);

/// A caller with a faster CPU path refuses a software adapter before any device is opened; a
/// hardware adapter is opened either way.
#[test]
fn a_software_adapter_is_refused_when_asked() {
    let Some(g) = common::gpu() else { return };
    let software = g.adapter().device_type == "Cpu";
    match pollster::block_on(gpu::Gpu::new_async_with(gpu::BackendChoice::Auto, false)) {
        Err(gpu::GpuError::SoftwareAdapter { adapter }) => {
            assert!(software, "{adapter} refused as software, but the adapter found is {:?}", g.adapter());
        }
        Err(e) => panic!("{e}"),
        Ok(h) => assert!(!software && h.adapter().device_type != "Cpu", "{:?}", h.adapter()),
    }
}
