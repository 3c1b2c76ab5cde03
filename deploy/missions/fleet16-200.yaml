# Scale mission: 16 vehicles and 200 targets over a 3 km square field, four no-fly zones
# (an airfield, a substation, a prison, a hospital helipad; 25 m margin) and one threat area.
# Targets drawn once with numpy.random.default_rng(16200).uniform(50, 2950) outside the grown
# zones, rounded to 0.1 m; every 10th target has a rate that doubles after 10 minutes and every
# 7th a linear cost. Used by bench/bench_scale.py (set-up and a 1000-step batch run).
name: fleet16-200
revision: 1
origin: {lat: 40.85, lon: 14.27, alt: 12.0}
altitude_m: 80.0

roi: [[0, 0], [3000, 0], [3000, 3000], [0, 3000]]

targets:
  - {id: t001, position: [923.8, 1869.9], p_e: 5.0e-04}
  - {id: t002, position: [2508.5, 2123.9], p_e: 1.0e-03}
  - {id: t003, position: [1514.6, 2483.0], p_e: 1.5e-03}
  - {id: t004, position: [1211.3, 2414.6], p_e: 2.0e-03}
  - {id: t005, position: [1028.1, 2874.9], p_e: 5.0e-04}
  - {id: t006, position: [1925.9, 1382.9], p_e: 1.0e-03}
  - {id: t007, position: [1649.8, 1193.8], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t008, position: [2629.3, 2648.8], p_e: 2.0e-03}
  - {id: t009, position: [67.1, 2848.7], p_e: 5.0e-04}
  - {id: t010, position: [2115.8, 1210.5], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t011, position: [1498.8, 1884.8], p_e: 1.5e-03}
  - {id: t012, position: [2778.4, 1261.0], p_e: 2.0e-03}
  - {id: t013, position: [1081.8, 2599.3], p_e: 5.0e-04}
  - {id: t014, position: [1533.8, 2939.6], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t015, position: [1682.7, 1601.4], p_e: 1.5e-03}
  - {id: t016, position: [1033.8, 2358.1], p_e: 2.0e-03}
  - {id: t017, position: [2770.5, 2944.4], p_e: 5.0e-04}
  - {id: t018, position: [2639.9, 1655.2], p_e: 1.0e-03}
  - {id: t019, position: [2877.2, 2118.7], p_e: 1.5e-03}
  - {id: t020, position: [421.7, 568.7], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t021, position: [1834.2, 1736.9], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t022, position: [713.9, 324.1], p_e: 1.0e-03}
  - {id: t023, position: [1839.8, 1819.1], p_e: 1.5e-03}
  - {id: t024, position: [2883.9, 2067.1], p_e: 2.0e-03}
  - {id: t025, position: [1482.9, 2842.8], p_e: 5.0e-04}
  - {id: t026, position: [2471.5, 1231.0], p_e: 1.0e-03}
  - {id: t027, position: [1422.1, 1996.0], p_e: 1.5e-03}
  - {id: t028, position: [1697.9, 2274.1], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t029, position: [2059.4, 497.1], p_e: 5.0e-04}
  - {id: t030, position: [2086.7, 624.5], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t031, position: [1303.3, 195.0], p_e: 1.5e-03}
  - {id: t032, position: [778.5, 2885.6], p_e: 2.0e-03}
  - {id: t033, position: [1244.6, 1833.4], p_e: 5.0e-04}
  - {id: t034, position: [2332.8, 265.4], p_e: 1.0e-03}
  - {id: t035, position: [478.4, 1002.1], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t036, position: [954.2, 2585.0], p_e: 2.0e-03}
  - {id: t037, position: [734.1, 1253.2], p_e: 5.0e-04}
  - {id: t038, position: [2501.6, 1409.5], p_e: 1.0e-03}
  - {id: t039, position: [868.7, 2237.8], p_e: 1.5e-03}
  - {id: t040, position: [867.3, 1309.4], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t041, position: [1266.7, 1936.5], p_e: 5.0e-04}
  - {id: t042, position: [2601.6, 2882.5], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t043, position: [2822.5, 2199.2], p_e: 1.5e-03}
  - {id: t044, position: [1498.6, 1613.0], p_e: 2.0e-03}
  - {id: t045, position: [963.0, 612.4], p_e: 5.0e-04}
  - {id: t046, position: [287.9, 1092.1], p_e: 1.0e-03}
  - {id: t047, position: [96.8, 394.9], p_e: 1.5e-03}
  - {id: t048, position: [1892.4, 162.7], p_e: 2.0e-03}
  - {id: t049, position: [2757.9, 2944.2], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t050, position: [660.6, 1137.7], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t051, position: [1102.4, 873.9], p_e: 1.5e-03}
  - {id: t052, position: [1064.0, 2316.7], p_e: 2.0e-03}
  - {id: t053, position: [772.0, 1991.8], p_e: 5.0e-04}
  - {id: t054, position: [1223.4, 309.8], p_e: 1.0e-03}
  - {id: t055, position: [333.5, 2396.5], p_e: 1.5e-03}
  - {id: t056, position: [1851.6, 1058.3], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t057, position: [2062.9, 1570.7], p_e: 5.0e-04}
  - {id: t058, position: [1943.2, 972.2], p_e: 1.0e-03}
  - {id: t059, position: [1205.7, 2759.8], p_e: 1.5e-03}
  - {id: t060, position: [1870.4, 2173.4], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t061, position: [1843.9, 943.7], p_e: 5.0e-04}
  - {id: t062, position: [2180.8, 1265.4], p_e: 1.0e-03}
  - {id: t063, position: [1209.4, 1900.0], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t064, position: [960.1, 2524.3], p_e: 2.0e-03}
  - {id: t065, position: [516.0, 704.4], p_e: 5.0e-04}
  - {id: t066, position: [752.6, 1192.6], p_e: 1.0e-03}
  - {id: t067, position: [524.1, 834.0], p_e: 1.5e-03}
  - {id: t068, position: [2563.1, 2174.7], p_e: 2.0e-03}
  - {id: t069, position: [1817.6, 974.4], p_e: 5.0e-04}
  - {id: t070, position: [90.8, 1704.0], p_e: [[0, 1.0e-3], [600, 2.0e-3]], cost: {kind: linear, c: 0.05}}
  - {id: t071, position: [1909.7, 1557.1], p_e: 1.5e-03}
  - {id: t072, position: [687.0, 733.4], p_e: 2.0e-03}
  - {id: t073, position: [1770.9, 253.1], p_e: 5.0e-04}
  - {id: t074, position: [160.1, 2818.8], p_e: 1.0e-03}
  - {id: t075, position: [688.6, 1480.3], p_e: 1.5e-03}
  - {id: t076, position: [1450.9, 1604.8], p_e: 2.0e-03}
  - {id: t077, position: [65.1, 465.2], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t078, position: [734.7, 1489.7], p_e: 1.0e-03}
  - {id: t079, position: [291.6, 1905.1], p_e: 1.5e-03}
  - {id: t080, position: [180.1, 305.4], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t081, position: [2263.7, 277.1], p_e: 5.0e-04}
  - {id: t082, position: [478.8, 1681.7], p_e: 1.0e-03}
  - {id: t083, position: [1166.8, 2263.2], p_e: 1.5e-03}
  - {id: t084, position: [1223.1, 945.5], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t085, position: [121.7, 1368.6], p_e: 5.0e-04}
  - {id: t086, position: [1807.2, 2336.4], p_e: 1.0e-03}
  - {id: t087, position: [2161.4, 2657.6], p_e: 1.5e-03}
  - {id: t088, position: [2474.8, 1568.9], p_e: 2.0e-03}
  - {id: t089, position: [1870.0, 1368.1], p_e: 5.0e-04}
  - {id: t090, position: [995.6, 83.5], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t091, position: [2082.0, 2168.9], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t092, position: [249.9, 2801.5], p_e: 2.0e-03}
  - {id: t093, position: [499.8, 578.1], p_e: 5.0e-04}
  - {id: t094, position: [2783.0, 1923.4], p_e: 1.0e-03}
  - {id: t095, position: [986.5, 1166.1], p_e: 1.5e-03}
  - {id: t096, position: [2275.1, 1794.2], p_e: 2.0e-03}
  - {id: t097, position: [1265.3, 453.4], p_e: 5.0e-04}
  - {id: t098, position: [1612.2, 1101.2], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t099, position: [2634.5, 1176.6], p_e: 1.5e-03}
  - {id: t100, position: [2630.1, 2007.2], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t101, position: [2905.4, 626.9], p_e: 5.0e-04}
  - {id: t102, position: [1068.4, 521.7], p_e: 1.0e-03}
  - {id: t103, position: [1331.1, 351.0], p_e: 1.5e-03}
  - {id: t104, position: [2569.7, 1989.4], p_e: 2.0e-03}
  - {id: t105, position: [2933.8, 2535.5], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t106, position: [377.0, 1813.8], p_e: 1.0e-03}
  - {id: t107, position: [1984.3, 460.1], p_e: 1.5e-03}
  - {id: t108, position: [2851.7, 945.7], p_e: 2.0e-03}
  - {id: t109, position: [2401.7, 2239.8], p_e: 5.0e-04}
  - {id: t110, position: [1697.9, 768.1], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t111, position: [1075.2, 1103.0], p_e: 1.5e-03}
  - {id: t112, position: [2046.6, 1883.1], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t113, position: [912.5, 552.7], p_e: 5.0e-04}
  - {id: t114, position: [2726.6, 1934.3], p_e: 1.0e-03}
  - {id: t115, position: [1538.9, 2276.7], p_e: 1.5e-03}
  - {id: t116, position: [1692.1, 1948.4], p_e: 2.0e-03}
  - {id: t117, position: [784.2, 80.6], p_e: 5.0e-04}
  - {id: t118, position: [1295.5, 1728.0], p_e: 1.0e-03}
  - {id: t119, position: [1177.4, 100.4], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t120, position: [2547.0, 1541.8], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t121, position: [2195.4, 401.4], p_e: 5.0e-04}
  - {id: t122, position: [307.8, 2647.9], p_e: 1.0e-03}
  - {id: t123, position: [231.0, 2906.4], p_e: 1.5e-03}
  - {id: t124, position: [599.9, 1590.0], p_e: 2.0e-03}
  - {id: t125, position: [1871.3, 2306.6], p_e: 5.0e-04}
  - {id: t126, position: [1942.9, 1720.6], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t127, position: [1996.3, 684.6], p_e: 1.5e-03}
  - {id: t128, position: [2242.9, 1066.4], p_e: 2.0e-03}
  - {id: t129, position: [2753.0, 450.2], p_e: 5.0e-04}
  - {id: t130, position: [455.9, 272.5], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t131, position: [1330.4, 2639.8], p_e: 1.5e-03}
  - {id: t132, position: [1568.0, 2616.2], p_e: 2.0e-03}
  - {id: t133, position: [855.1, 1042.8], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t134, position: [2757.6, 2726.4], p_e: 1.0e-03}
  - {id: t135, position: [585.6, 2881.9], p_e: 1.5e-03}
  - {id: t136, position: [2359.8, 1118.2], p_e: 2.0e-03}
  - {id: t137, position: [653.5, 1575.7], p_e: 5.0e-04}
  - {id: t138, position: [72.2, 858.8], p_e: 1.0e-03}
  - {id: t139, position: [249.3, 332.0], p_e: 1.5e-03}
  - {id: t140, position: [2046.6, 1455.9], p_e: [[0, 1.0e-3], [600, 2.0e-3]], cost: {kind: linear, c: 0.05}}
  - {id: t141, position: [371.0, 1707.8], p_e: 5.0e-04}
  - {id: t142, position: [2103.7, 2726.1], p_e: 1.0e-03}
  - {id: t143, position: [2489.9, 347.7], p_e: 1.5e-03}
  - {id: t144, position: [2348.0, 1176.3], p_e: 2.0e-03}
  - {id: t145, position: [1457.3, 278.2], p_e: 5.0e-04}
  - {id: t146, position: [898.6, 729.8], p_e: 1.0e-03}
  - {id: t147, position: [146.1, 1764.5], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t148, position: [329.2, 1320.3], p_e: 2.0e-03}
  - {id: t149, position: [2036.8, 1574.5], p_e: 5.0e-04}
  - {id: t150, position: [1612.5, 2436.7], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t151, position: [950.3, 2314.6], p_e: 1.5e-03}
  - {id: t152, position: [851.8, 2735.9], p_e: 2.0e-03}
  - {id: t153, position: [793.8, 714.4], p_e: 5.0e-04}
  - {id: t154, position: [900.4, 74.1], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t155, position: [1746.6, 2393.0], p_e: 1.5e-03}
  - {id: t156, position: [1692.9, 452.3], p_e: 2.0e-03}
  - {id: t157, position: [2018.0, 2514.3], p_e: 5.0e-04}
  - {id: t158, position: [2853.6, 2683.4], p_e: 1.0e-03}
  - {id: t159, position: [1834.9, 560.3], p_e: 1.5e-03}
  - {id: t160, position: [1441.6, 998.3], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t161, position: [2147.4, 1792.6], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t162, position: [154.9, 1398.9], p_e: 1.0e-03}
  - {id: t163, position: [1650.4, 1240.0], p_e: 1.5e-03}
  - {id: t164, position: [746.7, 780.9], p_e: 2.0e-03}
  - {id: t165, position: [2621.7, 2031.3], p_e: 5.0e-04}
  - {id: t166, position: [988.2, 2567.4], p_e: 1.0e-03}
  - {id: t167, position: [690.0, 533.7], p_e: 1.5e-03}
  - {id: t168, position: [1884.6, 1463.3], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t169, position: [1080.8, 240.6], p_e: 5.0e-04}
  - {id: t170, position: [219.2, 203.9], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t171, position: [2439.4, 247.4], p_e: 1.5e-03}
  - {id: t172, position: [658.9, 1212.6], p_e: 2.0e-03}
  - {id: t173, position: [1370.1, 2530.7], p_e: 5.0e-04}
  - {id: t174, position: [925.8, 55.4], p_e: 1.0e-03}
  - {id: t175, position: [170.2, 1863.3], p_e: 1.5e-03, cost: {kind: linear, c: 0.05}}
  - {id: t176, position: [94.9, 2087.3], p_e: 2.0e-03}
  - {id: t177, position: [2765.5, 2064.6], p_e: 5.0e-04}
  - {id: t178, position: [1565.8, 959.1], p_e: 1.0e-03}
  - {id: t179, position: [1755.1, 1742.2], p_e: 1.5e-03}
  - {id: t180, position: [993.7, 2893.6], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t181, position: [98.9, 145.9], p_e: 5.0e-04}
  - {id: t182, position: [149.1, 2355.6], p_e: 1.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t183, position: [1883.4, 2075.6], p_e: 1.5e-03}
  - {id: t184, position: [809.9, 252.5], p_e: 2.0e-03}
  - {id: t185, position: [356.8, 2266.6], p_e: 5.0e-04}
  - {id: t186, position: [876.1, 2297.7], p_e: 1.0e-03}
  - {id: t187, position: [284.6, 518.3], p_e: 1.5e-03}
  - {id: t188, position: [723.1, 125.4], p_e: 2.0e-03}
  - {id: t189, position: [339.6, 2579.1], p_e: 5.0e-04, cost: {kind: linear, c: 0.05}}
  - {id: t190, position: [1553.4, 2731.9], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}
  - {id: t191, position: [1785.6, 640.0], p_e: 1.5e-03}
  - {id: t192, position: [218.7, 688.8], p_e: 2.0e-03}
  - {id: t193, position: [2866.1, 1239.7], p_e: 5.0e-04}
  - {id: t194, position: [1603.1, 2722.1], p_e: 1.0e-03}
  - {id: t195, position: [1706.9, 1256.5], p_e: 1.5e-03}
  - {id: t196, position: [2277.6, 1625.9], p_e: 2.0e-03, cost: {kind: linear, c: 0.05}}
  - {id: t197, position: [1643.2, 2139.9], p_e: 5.0e-04}
  - {id: t198, position: [1527.8, 2481.4], p_e: 1.0e-03}
  - {id: t199, position: [923.7, 860.8], p_e: 1.5e-03}
  - {id: t200, position: [60.5, 453.4], p_e: [[0, 1.0e-3], [600, 2.0e-3]]}

no_fly_zones:
  - {id: airfield, polygon: [[1200, 1300], [1750, 1300], [1750, 1550], [1200, 1550]]}
  - {id: substation, polygon: [[400, 2200], [700, 2150], [780, 2450], [520, 2600], [380, 2450]]}
  - {id: prison, polygon: [[2300, 500], [2650, 560], [2600, 900], [2250, 850]]}
  - {id: hospital-pad, polygon: [[2200, 2300], [2450, 2300], [2450, 2500], [2200, 2500]]}
nfz_margin_m: 25.0

threats:
  - {id: quarry, polygon: [[600, 400], [1300, 400], [1300, 1000], [600, 1000]], penalty: 0.002}

vehicles:
  - {id: 1, home: [60, 60]}
  - {id: 2, home: [100, 60]}
  - {id: 3, home: [140, 60]}
  - {id: 4, home: [180, 60]}
  - {id: 5, home: [60, 100]}
  - {id: 6, home: [100, 100]}
  - {id: 7, home: [140, 100]}
  - {id: 8, home: [180, 100]}
  - {id: 9, home: [60, 140]}
  - {id: 10, home: [100, 140]}
  - {id: 11, home: [140, 140]}
  - {id: 12, home: [180, 140]}
  - {id: 13, home: [60, 180]}
  - {id: 14, home: [100, 180]}
  - {id: 15, home: [140, 180]}
  - {id: 16, home: [180, 180]}

v0: 15.0        # m/s cruise speed
step_s: 1.0
t_obs: 4.0
t_w: 120.0      # about (targets / vehicles) x (mean leg) / v0 is far longer: the window holds a few legs
epoch_s: 2.0
beta: 0.8

dsa: {p: 0.3, n_neg: 3, round_timeout_s: 0.2}
planner: {rank: rate}
fuel: {capacity: 100.0, burn_per_m: 0.0008, f_min: 10.0}   # 125 km of range
goal: {kind: min_eci}
