# sourceseek RT-DETR-R18: RT-DETR with a ResNet-18-class backbone, for one small object on a 120x200 camera image
# (letterboxed to 128 x 160, as RT-DETR-tiny). Built from ultralytics modules only, so it loads offline.
# Backbone: ResNet's 7x7 stride-2 stem + 3x3 max-pool (ultralytics ResNetLayer, is_first), then four stages of
# [2, 2, 2, 2] basic residual blocks at 64/128/256/512 channels. ultralytics' ResNetBlock is a bottleneck (its
# parse_model assumes an expansion of 4), so a basic block is a Bottleneck with k = (3, 3) and e = 1.0 (two 3x3
# conv-BN-SiLU and the identity shortcut); each stage after the first is entered through a 3x3 stride-2 Conv
# (ResNet-18 strides its first block's conv and adds a 1x1 projection shortcut instead).
# Neck/decoder as RT-DETR-R18's (hidden dim 256, RepC3 with 1 block at expansion 0.5, AIFI FFN 1024 with 8 heads;
# RTDETRDecoder with 300 queries, 4 sampling points, 8 heads, 3 decoder layers, FFN 1024).
# Trained from scratch (pretrained=False; no hub weights exist here). `sourceseek train rtdetr --arch r18`.
nc: 1

backbone:
  # [from, repeats, module, args]
  - [-1, 1, ResNetLayer, [3, 64, 1, True, 1]] # 0-P2/4: conv 7x7 s2 + max-pool s2
  - [-1, 2, Bottleneck, [64, True, 1, [3, 3], 1.0]] # 1: stage 1, 2 basic blocks
  - [-1, 1, Conv, [128, 3, 2]] # 2-P3/8
  - [-1, 2, Bottleneck, [128, True, 1, [3, 3], 1.0]] # 3: stage 2
  - [-1, 1, Conv, [256, 3, 2]] # 4-P4/16
  - [-1, 2, Bottleneck, [256, True, 1, [3, 3], 1.0]] # 5: stage 3
  - [-1, 1, Conv, [512, 3, 2]] # 6-P5/32
  - [-1, 2, Bottleneck, [512, True, 1, [3, 3], 1.0]] # 7: stage 4

head:
  - [-1, 1, Conv, [256, 1, 1, None, 1, 1, False]] # 8 input_proj.2
  - [-1, 1, AIFI, [1024, 8]] # 9
  - [-1, 1, Conv, [256, 1, 1]] # 10, Y5, lateral_convs.0

  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 11
  - [5, 1, Conv, [256, 1, 1, None, 1, 1, False]] # 12 input_proj.1
  - [[-2, -1], 1, Concat, [1]] # 13
  - [-1, 1, RepC3, [256, 0.5]] # 14, fpn_blocks.0
  - [-1, 1, Conv, [256, 1, 1]] # 15, Y4, lateral_convs.1

  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 16
  - [3, 1, Conv, [256, 1, 1, None, 1, 1, False]] # 17 input_proj.0
  - [[-2, -1], 1, Concat, [1]] # 18
  - [-1, 1, RepC3, [256, 0.5]] # 19, X3, fpn_blocks.1

  - [-1, 1, Conv, [256, 3, 2]] # 20, downsample_convs.0
  - [[-1, 15], 1, Concat, [1]] # 21 cat Y4
  - [-1, 1, RepC3, [256, 0.5]] # 22, F4, pan_blocks.0

  - [-1, 1, Conv, [256, 3, 2]] # 23, downsample_convs.1
  - [[-1, 10], 1, Concat, [1]] # 24 cat Y5
  - [-1, 1, RepC3, [256, 0.5]] # 25, F5, pan_blocks.1

  # RTDETRDecoder(nc, ch, hd=256, nq=300, ndp=4, nh=8, ndl=3, d_ffn=1024)
  - [[19, 22, 25], 1, RTDETRDecoder, [nc, 256, 300, 4, 8, 3, 1024]] # 26
