WITH v AS (
SELECT rig, date, value FROM kpi_runs WHERE kpi = '${kpi}'),
r AS (SELECT rig, date, value, ROW_NUMBER() OVER (PARTITION BY rig, date ORDER BY value) AS rn, COUNT(*) OVER (PARTITION BY rig, date ) AS n FROM v WHERE value IS NOT NULL),
q AS (SELECT rig, date, value, rn, n, CAST(n - 1 AS DOUBLE) * 500 / 1000 AS i500, CAST(n - 1 AS DOUBLE) * 900 / 1000 AS i900 FROM r),
s AS (SELECT rig, date, MAX(n) AS n, AVG(value) AS mean, MAX(value) AS max, MAX(CASE WHEN rn = FLOOR(i500) + 1 THEN value END) AS lo500, MAX(CASE WHEN rn = CEIL(i500) + 1 THEN value END) AS hi500, MAX(i500 - FLOOR(i500)) AS f500, MAX(CASE WHEN rn = FLOOR(i900) + 1 THEN value END) AS lo900, MAX(CASE WHEN rn = CEIL(i900) + 1 THEN value END) AS hi900, MAX(i900 - FLOOR(i900)) AS f900 FROM q GROUP BY rig, date)
SELECT rig, date, n, mean, max, lo500 + (hi500 - lo500) * f500 AS p50, lo900 + (hi900 - lo900) * f900 AS p90 FROM s ORDER BY rig, date