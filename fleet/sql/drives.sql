WITH d AS (
SELECT rig, drive, figure, date, value, COUNT(*) AS c, SUM(value) AS sv FROM (
SELECT rig, drive, figure, date, value FROM drive_runs) v WHERE value IS NOT NULL GROUP BY rig, drive, figure, date, value),
r AS (SELECT rig, drive, figure, date, value, c, sv, SUM(c) OVER (PARTITION BY rig, drive, figure, date ORDER BY value ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW) AS cum, SUM(c) OVER (PARTITION BY rig, drive, figure, date ) AS n FROM d),
q AS (SELECT rig, drive, figure, date, value, c, sv, cum, n, CAST(n - 1 AS DOUBLE) * 500 / 1000 AS i500 FROM r),
s AS (SELECT rig, drive, figure, date, MAX(n) AS n, SUM(sv) / MAX(n) AS mean, MAX(value) AS max, MAX(CASE WHEN cum - c < FLOOR(i500) + 1 AND FLOOR(i500) + 1 <= cum THEN value END) AS lo500, MAX(CASE WHEN cum - c < CEIL(i500) + 1 AND CEIL(i500) + 1 <= cum THEN value END) AS hi500, MAX(i500 - FLOOR(i500)) AS f500 FROM q GROUP BY rig, drive, figure, date)
SELECT rig, drive, figure, date, n, mean, max, lo500 + (hi500 - lo500) * f500 AS p50 FROM s ORDER BY rig, drive, figure, date