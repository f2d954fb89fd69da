WITH v AS (
SELECT rig, drive, figure, date, value FROM drive_runs),
r AS (SELECT rig, drive, figure, date, value, ROW_NUMBER() OVER (PARTITION BY rig, drive, figure, date ORDER BY value) AS rn, COUNT(*) OVER (PARTITION BY rig, drive, figure, date ) AS n FROM v WHERE value IS NOT NULL),
q AS (SELECT rig, drive, figure, date, value, rn, n, CAST(n - 1 AS DOUBLE) * 500 / 1000 AS i500 FROM r),
s AS (SELECT rig, drive, figure, date, MAX(n) AS n, AVG(value) AS mean, MAX(value) AS max, MAX(CASE WHEN rn = FLOOR(i500) + 1 THEN value END) AS lo500, MAX(CASE WHEN rn = CEIL(i500) + 1 THEN value END) AS hi500, MAX(i500 - FLOOR(i500)) AS f500 FROM q GROUP BY rig, drive, figure, date)
SELECT rig, drive, figure, date, n, mean, max, lo500 + (hi500 - lo500) * f500 AS p50 FROM s ORDER BY rig, drive, figure, date