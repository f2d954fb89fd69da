SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'rms_mm' AS kpi, CAST(tracking_position_mm_rms AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND tracking_position_mm_rms IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'max_mm' AS kpi, CAST(tracking_position_mm_max_abs AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND tracking_position_mm_max_abs IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'motor_load' AS kpi, CAST(motor_load_n2m2s AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND motor_load_n2m2s IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'unproductive_rms' AS kpi, CAST(unproductive_rms_nm AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND unproductive_rms_nm IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'lateness_p99' AS kpi, CAST(timing_lateness_us_p99 AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND timing_lateness_us_p99 IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'lateness_p999' AS kpi, CAST(timing_lateness_us_p999 AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND timing_lateness_us_p999 IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 'feedback_missing' AS kpi, CAST(drives_1_feedback_missing_cycles + drives_2_feedback_missing_cycles + drives_3_feedback_missing_cycles + drives_4_feedback_missing_cycles AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_1_feedback_missing_cycles IS NOT NULL
