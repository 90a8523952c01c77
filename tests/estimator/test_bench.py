from estimator.bench import bench_estimator


def test_bench_reports_the_real_time_key():
    result = bench_estimator(repeats=2, batch=2, thesis=False, cuda=False)
    assert result["gat_default_batch1_hz"] > 0
    for arch in ("gat", "mlp", "gat_global", "gat_camera"):
        assert result[f"{arch}_default_batch1_ms"] > 0 and result[f"{arch}_default_batch2_samples_per_s"] > 0
        assert result[f"{arch}_default_weights_mb"] < 25
    ratio = result["gat_over_mlp_default_batch1_latency_ratio"]
    assert ratio == result["gat_default_batch1_ms"] / result["mlp_default_batch1_ms"]
    assert result["predict_fit_batch1_ms"] > 0 and result["predict_default_batch1_hz"] > 0
    assert result["predict_fit_over_plain_batch1_latency_ratio"] == (result["predict_fit_batch1_ms"]
                                                                     / result["predict_plain_batch1_ms"])
    assert result["predict_symmetries8_over_default_batch1_latency_ratio"] == (
        result["predict_symmetries8_batch1_ms"] / result["predict_default_batch1_ms"])
    assert result["predict_track_over_default_batch1_latency_ratio"] == (
        result["predict_track_batch1_ms"] / result["predict_default_batch1_ms"])
