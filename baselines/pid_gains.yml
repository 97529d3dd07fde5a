# PID + velocity feedforward gains, written by `python -m baselines.tune_pid --episodes 8 --seconds 4` (see baselines/tune_pid.py).
gains:
  k_p: 56.0
  k_d: 5.6
  k_i: 1400.0
  k_v: 2.8
objective: mean per-step reward, default weights, mixed preset
episodes: 8
episode_seconds: 4.0
seeds_from: 500
stages:
- stage: '1: k_p x k_d'
  grid:
    k_p:
    - 10.0
    - 20.0
    - 40.0
    - 80.0
    - 160.0
    - 320.0
    k_d:
    - 0.0
    - 0.5
    - 1.0
    - 2.0
    - 4.0
    - 8.0
  points:
  - k_p: 10.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -17.799281024713608
  - k_p: 10.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -15.110250504745881
  - k_p: 10.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -12.918671139847843
  - k_p: 10.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -9.624571914047404
  - k_p: 10.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -6.62586001026852
  - k_p: 10.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -4.061595595341744
  - k_p: 20.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -8.406272678727724
  - k_p: 20.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -6.831507681868592
  - k_p: 20.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -5.756010425906129
  - k_p: 20.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -4.361784870063507
  - k_p: 20.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -3.722290955950062
  - k_p: 20.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -3.0581028530440126
  - k_p: 40.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -13.373046292504842
  - k_p: 40.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -6.337140140276896
  - k_p: 40.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -4.015578255528814
  - k_p: 40.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -2.1887750639787047
  - k_p: 40.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -2.0949302271845878
  - k_p: 40.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -2.265896571740751
  - k_p: 80.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -273.225401498811
  - k_p: 80.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -89.82237779239453
  - k_p: 80.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -26.60116765355288
  - k_p: 80.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -2.1809762039661895
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -1.8606530577794844
  - k_p: 80.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -2.1108187397641283
  - k_p: 160.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -742.4244894814794
  - k_p: 160.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -397.40802302113644
  - k_p: 160.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -205.82054739976996
  - k_p: 160.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -90.66032782028924
  - k_p: 160.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -9.04521163222819
  - k_p: 160.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -3.2217869570499835
  - k_p: 320.0
    k_d: 0.0
    k_i: 0.0
    k_v: 1.4
    objective: -1482.545651243052
  - k_p: 320.0
    k_d: 0.5
    k_i: 0.0
    k_v: 1.4
    objective: -1275.4883535903011
  - k_p: 320.0
    k_d: 1.0
    k_i: 0.0
    k_v: 1.4
    objective: -1080.2678020231513
  - k_p: 320.0
    k_d: 2.0
    k_i: 0.0
    k_v: 1.4
    objective: -720.3012914567705
  - k_p: 320.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -147.90756817939456
  - k_p: 320.0
    k_d: 8.0
    k_i: 0.0
    k_v: 1.4
    objective: -11.797283065184345
  best:
    k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
  best_objective: -1.8606530577794844
- stage: '2: k_v x k_i'
  grid:
    k_v:
    - 0.0
    - 0.7
    - 1.4
    - 2.1
    - 2.8
    k_i:
    - 0.0
    - 300.0
    - 1000.0
    - 3000.0
  points:
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 0.0
    objective: -3.7757592572316314
  - k_p: 80.0
    k_d: 4.0
    k_i: 300.0
    k_v: 0.0
    objective: -2.468546505050217
  - k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 0.0
    objective: -1.8894942358730975
  - k_p: 80.0
    k_d: 4.0
    k_i: 3000.0
    k_v: 0.0
    objective: -7.917691171174338
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 0.7
    objective: -2.5164955904098636
  - k_p: 80.0
    k_d: 4.0
    k_i: 300.0
    k_v: 0.7
    objective: -1.9929666103365677
  - k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 0.7
    objective: -1.7754489912621503
  - k_p: 80.0
    k_d: 4.0
    k_i: 3000.0
    k_v: 0.7
    objective: -8.117307837198858
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 1.4
    objective: -1.8606530577794844
  - k_p: 80.0
    k_d: 4.0
    k_i: 300.0
    k_v: 1.4
    objective: -1.7320319441649965
  - k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 1.4
    objective: -1.6912066019128473
  - k_p: 80.0
    k_d: 4.0
    k_i: 3000.0
    k_v: 1.4
    objective: -8.328984021840096
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 2.1
    objective: -1.8084479154014075
  - k_p: 80.0
    k_d: 4.0
    k_i: 300.0
    k_v: 2.1
    objective: -1.6856346403244913
  - k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.1
    objective: -1.6362883426160333
  - k_p: 80.0
    k_d: 4.0
    k_i: 3000.0
    k_v: 2.1
    objective: -8.553153801962234
  - k_p: 80.0
    k_d: 4.0
    k_i: 0.0
    k_v: 2.8
    objective: -2.3597730314346723
  - k_p: 80.0
    k_d: 4.0
    k_i: 300.0
    k_v: 2.8
    objective: -1.8537290487592746
  - k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
    objective: -1.6108767957934147
  - k_p: 80.0
    k_d: 4.0
    k_i: 3000.0
    k_v: 2.8
    objective: -8.789979522136642
  best:
    k_p: 80.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
  best_objective: -1.6108767957934147
- stage: '3.1: coordinate search x [0.5, 0.7, 1.4, 2.0]'
  points:
  - k_p: 40.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
    objective: -1.5528872319964424
  - k_p: 28.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
    objective: -5.78094271451205
  - k_p: 56.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
    objective: -1.3733584826134844
  - k_p: 112.0
    k_d: 4.0
    k_i: 1000.0
    k_v: 2.8
    objective: -2.539819425219391
  - k_p: 56.0
    k_d: 2.0
    k_i: 1000.0
    k_v: 2.8
    objective: -4.699704766609171
  - k_p: 56.0
    k_d: 2.8
    k_i: 1000.0
    k_v: 2.8
    objective: -1.4263825393917777
  - k_p: 56.0
    k_d: 5.6
    k_i: 1000.0
    k_v: 2.8
    objective: -1.3647007450858017
  - k_p: 56.0
    k_d: 11.2
    k_i: 1000.0
    k_v: 2.8
    objective: -1.941571428701623
  - k_p: 56.0
    k_d: 5.6
    k_i: 500.0
    k_v: 2.8
    objective: -1.5147014216392045
  - k_p: 56.0
    k_d: 5.6
    k_i: 700.0
    k_v: 2.8
    objective: -1.4282479834179365
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
    objective: -1.3329023862548275
  - k_p: 56.0
    k_d: 5.6
    k_i: 2800.0
    k_v: 2.8
    objective: -7.840055817577675
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 1.4
    objective: -1.3617347459916656
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 1.9599999999999997
    objective: -1.3424065075734863
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 3.9199999999999995
    objective: -1.3552069622120841
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 5.6
    objective: -1.4638988251634504
  best:
    k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
  best_objective: -1.3329023862548275
- stage: '3.2: coordinate search x [0.5, 0.7, 1.4, 2.0]'
  points:
  - k_p: 28.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
    objective: -7.049910971101656
  - k_p: 39.199999999999996
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
    objective: -1.9900640167136434
  - k_p: 78.39999999999999
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
    objective: -1.568807197085402
  - k_p: 112.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
    objective: -2.2459315670897833
  - k_p: 56.0
    k_d: 2.8
    k_i: 1400.0
    k_v: 2.8
    objective: -3.6284129059045473
  - k_p: 56.0
    k_d: 3.9199999999999995
    k_i: 1400.0
    k_v: 2.8
    objective: -1.4950559004414308
  - k_p: 56.0
    k_d: 7.839999999999999
    k_i: 1400.0
    k_v: 2.8
    objective: -1.6201607217913498
  - k_p: 56.0
    k_d: 11.2
    k_i: 1400.0
    k_v: 2.8
    objective: -1.8981151846184259
  - k_p: 56.0
    k_d: 5.6
    k_i: 700.0
    k_v: 2.8
    objective: -1.4282479834179365
  - k_p: 56.0
    k_d: 5.6
    k_i: 979.9999999999999
    k_v: 2.8
    objective: -1.367573069302681
  - k_p: 56.0
    k_d: 5.6
    k_i: 1959.9999999999998
    k_v: 2.8
    objective: -1.7931722366936282
  - k_p: 56.0
    k_d: 5.6
    k_i: 2800.0
    k_v: 2.8
    objective: -7.840055817577675
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 1.4
    objective: -1.3617347459916656
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 1.9599999999999997
    objective: -1.3424065075734863
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 3.9199999999999995
    objective: -1.3552069622120841
  - k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 5.6
    objective: -1.4638988251634504
  best:
    k_p: 56.0
    k_d: 5.6
    k_i: 1400.0
    k_v: 2.8
  best_objective: -1.3329023862548275
best_objective: -1.3329023862548275
smc_objective: -0.38189651539375197
evaluations: 81
wall_seconds: 158.20924057599996
