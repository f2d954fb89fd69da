SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 1 AS drive, 'hold_current_rms_a' AS figure, CAST(drives_1_hold_current_meas_a_rms AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_1_hold_current_meas_a_rms IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 1 AS drive, 'i2t_peak' AS figure, CAST(drives_1_i2t_peak AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_1_i2t_peak IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 1 AS drive, 'current_offset_a' AS figure, CAST(drives_1_current_offset_a AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_1_current_offset_a IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 1 AS drive, 'feedback_missing' AS figure, CAST(drives_1_feedback_missing_cycles AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_1_feedback_missing_cycles IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 2 AS drive, 'hold_current_rms_a' AS figure, CAST(drives_2_hold_current_meas_a_rms AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_2_hold_current_meas_a_rms IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 2 AS drive, 'i2t_peak' AS figure, CAST(drives_2_i2t_peak AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_2_i2t_peak IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 2 AS drive, 'current_offset_a' AS figure, CAST(drives_2_current_offset_a AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_2_current_offset_a IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 2 AS drive, 'feedback_missing' AS figure, CAST(drives_2_feedback_missing_cycles AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_2_feedback_missing_cycles IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 3 AS drive, 'hold_current_rms_a' AS figure, CAST(drives_3_hold_current_meas_a_rms AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_3_hold_current_meas_a_rms IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 3 AS drive, 'i2t_peak' AS figure, CAST(drives_3_i2t_peak AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_3_i2t_peak IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 3 AS drive, 'current_offset_a' AS figure, CAST(drives_3_current_offset_a AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_3_current_offset_a IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 3 AS drive, 'feedback_missing' AS figure, CAST(drives_3_feedback_missing_cycles AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_3_feedback_missing_cycles IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 4 AS drive, 'hold_current_rms_a' AS figure, CAST(drives_4_hold_current_meas_a_rms AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_4_hold_current_meas_a_rms IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 4 AS drive, 'i2t_peak' AS figure, CAST(drives_4_i2t_peak AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_4_i2t_peak IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 4 AS drive, 'current_offset_a' AS figure, CAST(drives_4_current_offset_a AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_4_current_offset_a IS NOT NULL
UNION ALL
SELECT run_id, rig, date, start_utc, version, commit, campaign_name, controller, trajectory_name, trajectory_sha256, host, kernel, 4 AS drive, 'feedback_missing' AS figure, CAST(drives_4_feedback_missing_cycles AS DOUBLE) AS value FROM runs WHERE ${runs_filter} AND drives_4_feedback_missing_cycles IS NOT NULL
