# Ground truth written by `fgcalib simulate scenario.yaml` (seed 2025).
# parameters: the real robot's errors vs nominal.urdf, in the calibration's parameterisation
# (origin: origin <- origin * Pose3(x, y, z, rpy); angle: real angle = reported + estimate).
# scenes: object centres in the base frame (m); poses: the TRUE arm configuration of each hold.
scenario: scenario.yaml
seed: 2025
base_frame: robot_base_link
noise:
  stereo: {sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004}
  view_sigma: 0.002
  joint_sigma: 0.0001
detector: {surface: true, drop: 0.05, label_flip: 0.03, false_positive: 0.02}
parameters:
  chest_camera_joint:
    kind: origin
    estimate: {x: 0.012, y: -0.015, z: 0.018, roll: 0.0, pitch: 0.0, yaw: 0.0}
  joint1: {kind: angle, estimate: 0.012}
  joint2: {kind: angle, estimate: -0.018}
  joint3: {kind: angle, estimate: 0.015}
  joint4: {kind: angle, estimate: -0.01}
  joint5: {kind: angle, estimate: 0.022}
  joint6: {kind: angle, estimate: -0.014}
  arm_camera_joint:
    kind: origin
    estimate: {x: 0.008, y: -0.011, z: 0.009, roll: 0.026, pitch: -0.02, yaw: 0.03}
uncalibrated: []
scenes:
- index: 0
  bag: scenes/scene_000.bag
  group: A
  start: 1700000000.0
  end: 1700000005.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.3455024352292869, 0.16357400640304987, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.4593138190474974, 0.2379045050784785, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.2693062572149921, -0.09127179516307055, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.479888851724515, 0.08793478249171466, 0.035]
  - id: 4
    label: apple
    radius: 0.035
    centre: [0.3559739623258765, -0.21842805270340593, 0.035]
  - id: 5
    label: orange
    radius: 0.04
    centre: [0.30185809522736257, 0.03951026454372886, 0.04]
  poses:
  - start: 1700000000.0
    end: 1700000002.0
    joints: {joint1: 0.06725507852949783, joint2: -1.173580652700915, joint3: 0.3329498866909556, joint4: 0.09889064165684032,
      joint5: 1.3370396790540608, joint6: 0.9457554356137854}
  - start: 1700000003.0
    end: 1700000005.0
    joints: {joint1: 0.17455584383803235, joint2: -1.162047293974719, joint3: 0.5280302206051738, joint4: 0.18460779799115407,
      joint5: 1.3333723842257055, joint6: 0.9552864596905419}
- index: 1
  bag: scenes/scene_001.bag
  group: B
  start: 1700000008.0
  end: 1700000013.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.4415026224488604, 0.036830912610012256, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.4628549503759646, 0.17601283068698165, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.32529560455235956, 0.1552643573778978, 0.035]
  - id: 3
    label: orange
    radius: 0.04
    centre: [0.37045681173538086, -0.12308936736026721, 0.04]
  poses:
  - start: 1700000008.0
    end: 1700000010.0
    joints: {joint1: 0.9450582381306141, joint2: -0.5347720346315727, joint3: 0.7909271252433326, joint4: -0.6123637832579002,
      joint5: 1.1800586831762976, joint6: 1.0468408349841463}
  - start: 1700000011.0
    end: 1700000013.0
    joints: {joint1: 0.7488701102550014, joint2: -0.4860568480796554, joint3: 0.7260280498994018, joint4: -0.38936605952228276,
      joint5: 1.196589483826647, joint6: 1.2293223171092413}
- index: 2
  bag: scenes/scene_002.bag
  group: C
  start: 1700000016.0
  end: 1700000021.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.3499971438413809, -0.17986575503034036, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.40278926658491776, 0.02895781679610937, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.2774370373545876, -0.009885503761826231, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.29184940375782564, 0.16259805782117875, 0.035]
  poses:
  - start: 1700000016.0
    end: 1700000018.0
    joints: {joint1: -0.8865298722026974, joint2: -0.5533415863318538, joint3: 0.5963879811358841, joint4: 0.257425840454358,
      joint5: 1.354022740169762, joint6: -0.848680113400073}
  - start: 1700000019.0
    end: 1700000021.0
    joints: {joint1: -0.8440375149988976, joint2: -0.6516720200029542, joint3: 0.6344354172367132, joint4: 0.2671740945376099,
      joint5: 1.4133604942631448, joint6: -0.9280437266316329}
- index: 3
  bag: scenes/scene_003.bag
  group: D
  start: 1700000024.0
  end: 1700000032.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.3199400872450938, -0.12628484876113333, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.26549634722433335, 0.08882616653827613, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.49754522889229624, -0.09235640615095841, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.45592426677005915, 0.026294162446241276, 0.035]
  - id: 4
    label: apple
    radius: 0.035
    centre: [0.468805538891417, 0.15450399085662975, 0.035]
  - id: 5
    label: orange
    radius: 0.04
    centre: [0.40063160709505863, -0.24551846253859877, 0.04]
  poses:
  - start: 1700000024.0
    end: 1700000026.0
    joints: {joint1: -1.251134196569073, joint2: -0.924953861603559, joint3: 1.0694681298134285, joint4: 0.9485346956829919,
      joint5: 1.1574293233667683, joint6: 1.422143087645297}
  - start: 1700000027.0
    end: 1700000029.0
    joints: {joint1: -1.2019144688851275, joint2: -0.9053763178773455, joint3: 1.051417717862472, joint4: 0.8578744823521505,
      joint5: 1.2171094908884288, joint6: 1.1994162779088833}
  - start: 1700000030.0
    end: 1700000032.0
    joints: {joint1: -1.266868192752894, joint2: -0.857750449731257, joint3: 1.1391664631144265, joint4: 0.8907021600390385,
      joint5: 1.21462714439511, joint6: 1.3382061157238072}
- index: 4
  bag: scenes/scene_004.bag
  group: A
  start: 1700000035.0
  end: 1700000043.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.40371287916457965, 0.044400535416435905, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.2979000953142775, -0.20028797270505289, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.34820415559979967, -0.090020226663304, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.49926649477596974, -0.0864128662099734, 0.035]
  poses:
  - start: 1700000035.0
    end: 1700000037.0
    joints: {joint1: 0.012359445832358505, joint2: -1.4204186435570887, joint3: 0.5584555778379411, joint4: 0.06638625684454269,
      joint5: 1.3554738261151051, joint6: 0.8066449532673479}
  - start: 1700000038.0
    end: 1700000040.0
    joints: {joint1: 0.056764645000658996, joint2: -1.152474355584413, joint3: 0.5827494464857566, joint4: 0.010172078572678253,
      joint5: 1.4522334158066132, joint6: 1.0428902477577862}
  - start: 1700000041.0
    end: 1700000043.0
    joints: {joint1: 0.05118470899022612, joint2: -1.2342806391893135, joint3: 0.33003639904914434, joint4: 0.04116288364270575,
      joint5: 1.4575840486774982, joint6: 0.942055241377349}
- index: 5
  bag: scenes/scene_005.bag
  group: B
  start: 1700000046.0
  end: 1700000054.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.3617108840230815, -0.09283798708640617, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.4918810492171782, 0.03207726058950866, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.4830857705602896, -0.11283666804145764, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.25825272216696926, 0.10033928269690179, 0.035]
  - id: 4
    label: orange
    radius: 0.04
    centre: [0.38465485746750516, 0.12970421247419128, 0.04]
  poses:
  - start: 1700000046.0
    end: 1700000048.0
    joints: {joint1: 0.6890266331576967, joint2: -0.49252131739769345, joint3: 0.7988390637575151, joint4: -0.49443954245264843,
      joint5: 1.196948006581073, joint6: 1.0307799739797947}
  - start: 1700000049.0
    end: 1700000051.0
    joints: {joint1: 0.6845543846813829, joint2: -0.6731923511095037, joint3: 0.6821676644147548, joint4: -0.5795832813160101,
      joint5: 0.9890670011173164, joint6: 1.2031847948340535}
  - start: 1700000052.0
    end: 1700000054.0
    joints: {joint1: 0.6828482506674205, joint2: -0.6595700860452818, joint3: 0.5047772626782057, joint4: -0.5525745595329944,
      joint5: 1.0057641970413356, joint6: 1.1599391821471279}
- index: 6
  bag: scenes/scene_006.bag
  group: C
  start: 1700000057.0
  end: 1700000065.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.45570786117515016, 0.2483480373114303, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.40101561829987753, 0.03582650236684809, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.4757253397990765, -0.21590979328578452, 0.035]
  - id: 3
    label: orange
    radius: 0.04
    centre: [0.29124333399773183, -0.21610422138583374, 0.04]
  poses:
  - start: 1700000057.0
    end: 1700000059.0
    joints: {joint1: -0.7165901604593661, joint2: -0.6011163927780461, joint3: 0.5624747485034637, joint4: 0.39097167511290815,
      joint5: 1.215016435985707, joint6: -0.8892535538992918}
  - start: 1700000060.0
    end: 1700000062.0
    joints: {joint1: -0.9669136476359665, joint2: -0.8365602494320219, joint3: 0.5578679533721983, joint4: 0.3526432745625393,
      joint5: 1.4051208076267794, joint6: -0.973136577118266}
  - start: 1700000063.0
    end: 1700000065.0
    joints: {joint1: -0.8529177330812812, joint2: -0.6470991373633213, joint3: 0.4501765435616864, joint4: 0.3328315062357115,
      joint5: 1.4293180993092065, joint6: -0.9763408292251698}
- index: 7
  bag: scenes/scene_007.bag
  group: D
  start: 1700000068.0
  end: 1700000076.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.41145102823836466, 0.1252990886330066, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.41555224584970707, -0.013974501765663505, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.2840605255555244, -0.2461634745325233, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.26369617076858753, 0.2290901983637072, 0.035]
  - id: 4
    label: apple
    radius: 0.035
    centre: [0.44415807653361283, -0.19817093663898244, 0.035]
  poses:
  - start: 1700000068.0
    end: 1700000070.0
    joints: {joint1: -1.1314843103586694, joint2: -0.9300769939745767, joint3: 0.9153317509735983, joint4: 0.9656031949544002,
      joint5: 1.194530496556529, joint6: 1.2852698498260717}
  - start: 1700000071.0
    end: 1700000073.0
    joints: {joint1: -1.0699097136203222, joint2: -0.8644472551498856, joint3: 1.0037641185930695, joint4: 1.0659627636985856,
      joint5: 1.2499004072318203, joint6: 1.1842253811999268}
  - start: 1700000074.0
    end: 1700000076.0
    joints: {joint1: -1.0990233702535233, joint2: -0.8373405292676824, joint3: 1.04091874438525, joint4: 0.944512497683472,
      joint5: 1.1946843598356285, joint6: 1.333383505886179}
- index: 8
  bag: scenes/scene_008.bag
  group: A
  start: 1700000079.0
  end: 1700000084.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.3271421437490453, 0.03925001167829528, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.28506564168746906, -0.1921956569093073, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.45796811496317347, -0.21055351267065076, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.45016998195863134, 0.24607203240361603, 0.035]
  - id: 4
    label: apple
    radius: 0.035
    centre: [0.4281396336680254, -0.05462235172526009, 0.035]
  - id: 5
    label: orange
    radius: 0.04
    centre: [0.3502804812680267, 0.16242335169274347, 0.04]
  poses:
  - start: 1700000079.0
    end: 1700000081.0
    joints: {joint1: 0.018625789172185093, joint2: -1.2351838770531598, joint3: 0.35301621347105205, joint4: 0.20797765739644858,
      joint5: 1.4946283121828214, joint6: 0.826452221497836}
  - start: 1700000082.0
    end: 1700000084.0
    joints: {joint1: 0.16489521328625098, joint2: -1.3561552353897957, joint3: 0.3459396115251258, joint4: 0.02421676605214841,
      joint5: 1.4999641316276746, joint6: 1.0159209237553852}
- index: 9
  bag: scenes/scene_009.bag
  group: B
  start: 1700000087.0
  end: 1700000092.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.4150761306118055, 0.07151372538556172, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.2513021622409531, 0.22124078758435017, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.32157302022142936, -0.19636556861024168, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.4977915503322514, -0.15046080436507098, 0.035]
  - id: 4
    label: orange
    radius: 0.04
    centre: [0.29413547520831257, 0.04513373926407027, 0.04]
  poses:
  - start: 1700000087.0
    end: 1700000089.0
    joints: {joint1: 0.7260774254229724, joint2: -0.6204147237477402, joint3: 0.5706790759056963, joint4: -0.549737362457824,
      joint5: 0.9516268569311412, joint6: 1.0610084358046117}
  - start: 1700000090.0
    end: 1700000092.0
    joints: {joint1: 0.9203463570842532, joint2: -0.5280814054096795, joint3: 0.642742673180607, joint4: -0.5594949678507912,
      joint5: 1.1965834600829435, joint6: 1.162401566333185}
- index: 10
  bag: scenes/scene_010.bag
  group: C
  start: 1700000095.0
  end: 1700000100.0
  objects:
  - id: 0
    label: apple
    radius: 0.035
    centre: [0.41999632778443424, 0.16661331400637835, 0.035]
  - id: 1
    label: apple
    radius: 0.035
    centre: [0.3114176997187269, -0.05383665220494127, 0.035]
  - id: 2
    label: apple
    radius: 0.035
    centre: [0.4604567463008606, -0.13175462175973668, 0.035]
  - id: 3
    label: apple
    radius: 0.035
    centre: [0.3451245292512626, -0.17313167544959934, 0.035]
  - id: 4
    label: orange
    radius: 0.04
    centre: [0.2733994707730192, 0.24773592633659614, 0.04]
  poses:
  - start: 1700000095.0
    end: 1700000097.0
    joints: {joint1: -0.810270048480767, joint2: -0.5559983515575377, joint3: 0.42934790190629557, joint4: 0.3695630956423447,
      joint5: 1.3739909018074714, joint6: -0.9613361685826864}
  - start: 1700000098.0
    end: 1700000100.0
    joints: {joint1: -0.7723030665180424, joint2: -0.6607334014056725, joint3: 0.48592674270190916, joint4: 0.2699124280766014,
      joint5: 1.2536358084774772, joint6: -0.796670474253572}
